"""A small client for the socket API, so a measurement is a five-line script::

    from services.launcher.client import Client
    c = Client()                                  # the newest live run, no options
    c.config_set("edl", False)
    c.path_play("orbit")
    print(c.stats(frames=300)["cpu_ms"]["p99"])

Every method returns the reply's body (a dict) or raises :class:`ApiError` with the server's
sentence. One DEALER socket; each request waits at most ``timeout`` seconds.
"""
from __future__ import annotations

import base64
import itertools
from pathlib import Path

import zmq

from protocol.addresses import RunInfo, newest_run
from protocol.envelope import ProtocolError, from_json, make, to_json


class ApiError(RuntimeError):
    """The server answered with status error, or did not answer."""


class Client:
    def __init__(self, run: str | RunInfo | None = None, *, endpoint: str | None = None, timeout: float = 20.0):
        if endpoint is None:
            info = run if isinstance(run, RunInfo) else (RunInfo.read(run) if run else newest_run())
            if info is None:
                raise ApiError("no running pcvr found (start one with `pcvr run` or `pcvr demo`).")
            endpoint = info.addresses["api"]
            self.info = info
        else:
            self.info = None
        self.endpoint = endpoint
        self.timeout = timeout
        self.ctx = zmq.Context.instance()
        self.sock = self.ctx.socket(zmq.DEALER)
        self.sock.setsockopt(zmq.LINGER, 0)
        self.sock.connect(endpoint)
        self._ids = itertools.count(1)

    def request(self, mtype: str, body: dict | None = None, timeout: float | None = None) -> dict:
        rid = f"c{next(self._ids)}"
        self.sock.send(to_json(make(mtype, body or {}, sender="client", id=rid)))
        deadline = (timeout or self.timeout) * 1000
        while True:
            if not self.sock.poll(deadline):
                raise ApiError(f"no reply to {mtype!r} from {self.endpoint} within {timeout or self.timeout:.0f} s.")
            try:
                env = from_json(self.sock.recv())
            except ProtocolError as exc:
                raise ApiError(str(exc)) from None
            if env.id == rid:
                break
        if not env.ok:
            raise ApiError(env.error or "error")
        return env.body

    def raw(self, payload: bytes, timeout: float | None = None) -> dict:
        """Send arbitrary bytes (tests of malformed requests); returns the reply envelope as a dict."""
        self.sock.send(payload)
        if not self.sock.poll((timeout or self.timeout) * 1000):
            raise ApiError("no reply")
        return from_json(self.sock.recv()).to_dict()

    # ---- the API ------------------------------------------------------------------------------
    def status(self) -> dict:
        return self.request("status")

    def config_get(self, key: str | None = None) -> dict:
        return self.request("config_get", {"key": key} if key else {})

    def config_set(self, key: str | dict, value=None) -> dict:
        values = key if isinstance(key, dict) else {key: value}
        return self.request("config_set", {"values": values})

    def pose(self, position, yaw: float = 0.0, pitch: float = 0.0) -> dict:
        return self.request("pose_set", {"position": list(position), "yaw": yaw, "pitch": pitch})

    def path_play(self, path: str = "orbit", speed: float = 1.0, loop: bool = True) -> dict:
        return self.request("path_play", {"path": path, "speed": speed, "loop": loop})

    def stats(self, frames: int = 90, past: bool = False) -> dict:
        """Summary of the next ``frames`` frames (or, with ``past``, of the last ones already seen)."""
        return self.request("stats", {"frames": frames, "past": past}, timeout=max(self.timeout, 15 + frames / 10))

    def screenshot(self, eye: str = "left", path: str | Path | None = None) -> bytes:
        body = self.request("screenshot", {"eye": eye})
        png = base64.b64decode(body["png_base64"])
        if path is not None:
            Path(path).write_bytes(png)
        return png

    def send_input(self, kind: str, code: str, value=()) -> dict:
        return self.request("send_input", {"kind": kind, "code": code, "value": list(value)})

    def shutdown(self) -> dict:
        return self.request("shutdown")

    def close(self) -> None:
        self.sock.close(0)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
