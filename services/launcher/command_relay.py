"""Commands from API requests to the services, and their replies back to the requests.

Why held: a service that has not yet sent a heartbeat since it (re)started is not listening on
``control`` yet, and PUB/SUB would lose a command sent then; so a command waits until its
service is ready, is sent again if that process dies before answering, and a request held past
its deadline is answered with one sentence saying why. A reply that cannot be turned into an
answer is an error reply, never the end of the run.
"""
from __future__ import annotations

import logging
import time

from protocol import codec
from protocol import messages as M
from services.runtime.transport import send_envelope
from services.launcher import api

log = logging.getLogger("launcher")


class CommandRelay:
    """Part of :class:`~services.launcher.launcher.Launcher`: needs its ``sup``, ``control`` and
    ``api`` sockets, ``pending`` (command id -> held request) and ``command_timeout``."""

    def forward(self, target: str, name: str, args: dict, request: dict, timeout: float | None = None) -> None:
        """Send a command to ``target`` and answer ``request`` with its reply.

        A service that has not yet sent a heartbeat since it (re)started is not listening on
        ``control`` yet (PUB/SUB would lose the command): the command is *held* and sent on its
        first heartbeat. A command sent to a process that then dies is held again for the next
        one. Held past its deadline, the request is refused with one sentence.
        """
        timeout = self.command_timeout if timeout is None else timeout
        cmd_env = codec.envelope(M.Command(target, name, args), sender="launcher", id=f"cmd-{request['env'].id}-{time.monotonic_ns()}")
        child = self.sup.children[target]
        if child.fatal:
            self.reply(request, error=f"{target} is not running ({child.fatal}).")
            return
        request["answered"] = True          # its answer comes with the service's reply, or on expiry
        self.pending[cmd_env.id] = {**request, "deadline": time.monotonic() + timeout, "target": target,
                                    "cmd": cmd_env, "pid": 0}
        self._send_held()

    def _send_held(self) -> None:
        """Send held commands whose service is ready; hold again those whose process is gone."""
        for req in self.pending.values():
            child = self.sup.children[req["target"]]
            if req["pid"] and (req["pid"] != child.pid or not child.alive):
                req["pid"] = 0                      # its process died before it answered: resend
            if not req["pid"] and child.ready:
                req["pid"] = child.pid
                send_envelope(self.control, req["cmd"])

    def reply(self, request: dict, body: dict | None = None, error: str | None = None) -> None:
        api.reply(self.api, request, body, error)

    def _finish(self, req: dict, env) -> None:
        """Answer an API request with its service's reply; a reply that cannot be turned into an
        answer (a cut screenshot, a result of the wrong kind) is an error reply, not a crash."""
        try:
            api.finish_command(self, req, env)
        except Exception as exc:                    # noqa: BLE001
            log.warning("bad %r reply from %s: %s: %s", env.type, env.sender or "?", type(exc).__name__, exc)
            self.reply(req, error=f"{req['target']} sent a reply that could not be read ({type(exc).__name__}: {exc}).")

    def _expire(self, now: float) -> None:
        for cid, req in list(self.pending.items()):
            if now > req["deadline"]:
                del self.pending[cid]
                child = self.sup.children[req["target"]]
                if not req["pid"] and not child.fatal:
                    self.reply(req, error=f"{req['target']} is restarting; try again.")
                elif child.fatal:
                    self.reply(req, error=f"{req['target']} is not running ({child.fatal}).")
                else:
                    self.reply(req, error=f"{req['target']} did not answer in time.")
