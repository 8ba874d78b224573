"""API requests that render or interaction answer: sent on to them, their replies back.

Why held: a service that has not yet sent a heartbeat since it (re)started is not listening on
``control`` yet, and PUB/SUB would lose a request sent then; so a request waits until its
service is ready, is sent again if that process dies before answering, and a request held past
its deadline is answered with one sentence saying why. A reply that cannot be turned into an
answer is an error reply, never the end of the run.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

from protocol import codec
from protocol.envelope import Envelope
from services.launcher.api import ApiRequest, service_answer
from services.launcher.supervisor import Supervisor
from services.runtime.transport import send_envelope

log = logging.getLogger("launcher")


@dataclass
class HeldRequest:
    request: ApiRequest
    target: str
    envelope: Envelope  # the request as forwarded (its own id)
    deadline: float
    pid: int = 0  # the process it was sent to; 0: not sent (or to be sent again)


class CommandRelay:
    """Owns the forwarded requests; ``answer(request, msg=None, error=None)`` replies on the API."""

    def __init__(self, sup: Supervisor, control, answer: Callable, timeout: float):
        self.sup = sup
        self.control = control
        self.answer = answer
        self.timeout = timeout
        self.held: dict[str, HeldRequest] = {}  # forwarded id -> the request waiting for its reply

    def forward(self, target: str, msg, request: ApiRequest) -> None:
        """Send ``msg`` to ``target`` (sent when it is ready) and answer ``request`` with its reply."""
        child = self.sup.children[target]
        if child.fatal:
            self.answer(request, error=f"{target} is not running ({child.fatal}).")
            return
        env = codec.envelope(msg, sender="launcher", id=f"cmd-{request.env.id}-{time.monotonic_ns()}")
        request.answered = True  # its answer comes with the service's reply, or on expiry
        self.held[env.id] = HeldRequest(request, target, env, time.monotonic() + self.timeout)
        self.send_held()

    def waits_for(self, service: str) -> bool:
        return any(h.target == service for h in self.held.values())

    def send_held(self) -> None:
        """Send held requests whose service is ready; hold again those whose process is gone."""
        for h in self.held.values():
            child = self.sup.children[h.target]
            if h.pid and (h.pid != child.pid or not child.alive):
                h.pid = 0  # its process died before it answered: resend
            if not h.pid and child.ready:
                h.pid = child.pid
                send_envelope(self.control, h.envelope)

    def on_reply(self, env: Envelope, msg) -> None:
        """A service's reply (typed, or :class:`~protocol.codec.Failed`); one for no held request
        (expired, or answered twice) is dropped."""
        h = self.held.pop(env.id, None)
        if h is None:
            return
        try:
            out = service_answer(h.request, msg)
        except Exception as exc:
            log.warning("bad %r reply from %s: %s: %s", env.type, env.sender or "?", type(exc).__name__, exc)
            self.answer(
                h.request, error=f"{h.target} sent a reply that could not be read ({type(exc).__name__}: {exc})."
            )
            return
        if isinstance(out, codec.Failed):
            self.answer(h.request, error=out.error)
        else:
            self.answer(h.request, out)

    def expire(self, now: float) -> None:
        for hid, h in list(self.held.items()):
            if now > h.deadline:
                del self.held[hid]
                child = self.sup.children[h.target]
                if not h.pid and not child.fatal:
                    self.answer(h.request, error=f"{h.target} is restarting; try again.")
                elif child.fatal:
                    self.answer(h.request, error=f"{h.target} is not running ({child.fatal}).")
                else:
                    self.answer(h.request, error=f"{h.target} did not answer in time.")
