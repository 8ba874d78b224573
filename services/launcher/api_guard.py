"""Who may use a run's API: where it is reachable from other hosts, only holders of the run's key.

Why a guard in front of the dispatch: a request that fails the check must have no effect and get
no data, so it is refused before its JSON is even decoded into a request. Each refusal is counted
(``status.services`` is about services; the count is in the launcher's log and :attr:`refused`)
and logged once per peer address, so a scanner knocking every second fills no log.
"""

from __future__ import annotations

import logging

from protocol import auth

log = logging.getLogger("launcher")

MAX_LOGGED_PEERS = 1024


class ApiGuard:
    """The run's key (None: a loopback or ipc API that takes unsigned requests) and its checks."""

    def __init__(self, key: bytes | None, key_file: str = ""):
        self.key = key
        self.key_file = key_file
        self.verifier = auth.Verifier(key) if key else None
        self.refused = 0
        self._logged: set[str] = set()

    @property
    def required(self) -> bool:
        return self.verifier is not None

    def admit(self, signed: auth.Signed | None, payload: bytes, peer: str) -> str | None:
        """None when the request may be served; otherwise why it is refused."""
        if self.verifier is None:
            return None
        why = self.verifier.check(signed, payload)
        if why is not None:
            self.refused += 1
            if peer not in self._logged and len(self._logged) < MAX_LOGGED_PEERS:
                self._logged.add(peer)
                log.warning("refused an API request from %s: %s (logged once per peer)", peer or "a local peer", why)
        return why
