"""A small client for the socket API, so a measurement is a five-line script::

    from services.launcher.client import Client
    c = Client()                                  # the newest live run, no options
    c.config_set("edl", False)
    c.path_play("orbit")
    print(c.stats(frames=300)["cpu_ms"]["p99"])

or a measurement (world coordinates of the dataset, snapped to the nearest data point)::

    a = c.pick([636500.0, 849100.0, 420.0])
    b = c.pick([636900.0, 849300.0, 430.0])
    print(c.measure(a, b)["slope"])

Every method returns the reply's body (a dict) or raises :class:`ApiError` with the server's
sentence. One DEALER socket; each request waits at most ``timeout`` seconds.
"""
from __future__ import annotations

import base64
import itertools
from pathlib import Path

import numpy as np
import zmq

from protocol.addresses import RUN_FILE, RunInfo, newest_run, pid_alive
from protocol.envelope import ProtocolError, from_json, make, to_json


class ApiError(RuntimeError):
    """The server answered with status error, or did not answer."""


def _read_run(run) -> RunInfo:
    """The run file at ``run`` (a run directory or its run.json), or one sentence why not."""
    p = Path(run)
    f = p / RUN_FILE if p.is_dir() else p
    if not f.exists():
        stopped = (p if p.is_dir() else p.parent) / "run.stopped.json"
        if stopped.exists():
            raise ApiError(f"the run in {stopped.parent} has stopped (only {stopped.name} is left).")
        raise ApiError(f"no pcvr run at {run} (no {RUN_FILE} there; `pcvr api status` finds the newest live run).")
    try:
        return RunInfo.read(f)
    except (OSError, ValueError, TypeError) as exc:
        raise ApiError(f"{f} is not a pcvr run file ({exc.__class__.__name__}).") from None


class Client:
    def __init__(self, run: str | RunInfo | None = None, *, endpoint: str | None = None, timeout: float = 20.0):
        if endpoint is None:
            info = run if isinstance(run, RunInfo) else (_read_run(run) if run else newest_run())
            if info is None:
                raise ApiError("no running pcvr found (start one with `pcvr run` or `pcvr demo`).")
            if not isinstance(run, RunInfo) and run and info.launcher_pid and not pid_alive(info.launcher_pid):
                raise ApiError(f"the run in {info.run_dir} has stopped (its launcher, pid {info.launcher_pid}, is gone).")
            endpoint = info.addresses["api"]
            self.info = info
        else:
            self.info = None
        if not timeout or timeout <= 0:
            raise ApiError(f"the timeout must be a positive number of seconds, got {timeout}.")
        self.endpoint = endpoint
        self.timeout = timeout
        self.ctx = zmq.Context.instance()
        self.sock = self.ctx.socket(zmq.DEALER)
        self.sock.setsockopt(zmq.LINGER, 0)
        try:
            self.sock.connect(endpoint)
        except zmq.ZMQError as exc:
            self.sock.close(0)
            raise ApiError(f"cannot connect to the API endpoint {endpoint!r} ({str(exc.strerror).split(' (addr=')[0]}; "
                           "e.g. tcp://127.0.0.1:5555 or ipc:///path/api.sock).") from None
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

    # ---- measuring, transforms, navigation (answered by the interaction service) ---------------
    def pick(self, xyz, *, cloud: int | None = None, frame: str = "world", radius: float | None = None,
             scope: str = "all") -> dict:
        """Snap a world (or scene) coordinate to the nearest data point; returns the point (``id``,
        ``world``, ``quantized``, ``scene``, ``unit``, ``offset``, ``pick_ms``)."""
        return self.request("measure_pick", {"xyz": [float(v) for v in xyz], "cloud": cloud, "frame": frame,
                                             "radius": radius, "scope": scope})

    def pick_ray(self, origin, direction, *, frame: str = "scene", radius: float | None = None,
                 radius_px: float | None = None, scope: str = "resident", cloud: int | None = None) -> dict:
        """The first data point along a ray within ``radius`` world units or ``radius_px`` pixels."""
        return self.request("measure_ray", {"origin": [float(v) for v in origin],
                                            "direction": [float(v) for v in direction], "frame": frame,
                                            "radius": radius, "radius_px": radius_px, "scope": scope, "cloud": cloud})

    def measure(self, a, b) -> dict:
        """Distance from picked point ``a`` to ``b`` (ids or the dicts pick returned): ``dx, dy, dz``,
        ``horizontal``, ``vertical``, ``slope`` in the CRS ``unit``."""
        ref = lambda p: p["id"] if isinstance(p, dict) else str(p)
        return self.request("measure_distance", {"a": ref(a), "b": ref(b)})

    def measurements(self) -> dict:
        """Every picked point and measurement of the run."""
        return self.request("measure_list")

    def measure_clear(self) -> dict:
        return self.request("measure_clear")

    def transform(self, cloud: int = 0, *, scale: float | None = None, rotate_z: float | None = None,
                  pivot=None, reset: bool = False, matrix=None) -> dict:
        """Scale and/or rotate a cloud about its centre (or ``pivot``, scene); returns its model matrix."""
        return self.request("transform", {"cloud": int(cloud), "scale": scale, "rotate_z": rotate_z,
                                          "pivot": None if pivot is None else [float(v) for v in pivot],
                                          "reset": bool(reset),
                                          "matrix": None if matrix is None else np.ravel(matrix).astype(float).tolist()})

    def navigate(self, *, translate=None, yaw: float | None = None, teleport=None, reset: bool = False) -> dict:
        """Move the rig (any HMD): by ``translate``, turn by ``yaw``, put the head at ``teleport``."""
        return self.request("navigate", {"translate": None if translate is None else list(translate), "yaw": yaw,
                                         "teleport": None if teleport is None else list(teleport), "reset": reset})

    def shutdown(self) -> dict:
        return self.request("shutdown")

    def close(self) -> None:
        self.sock.close(0)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
