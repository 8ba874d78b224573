"""A small client for the socket API, so a measurement is a five-line script::

    from services.launcher.client import Client
    c = Client()                                  # the newest live run, no options
    c.config_set("edl", False)
    c.path_play("orbit")
    print(c.stats(frames=300).cpu_ms["p99"])

or a measurement (world coordinates of the dataset, snapped to the nearest data point)::

    a = c.pick([636500.0, 849100.0, 420.0])
    b = c.pick([636900.0, 849300.0, 430.0])
    print(c.measure(a, b).slope)

Every method builds a request of :mod:`protocol.api` and returns its typed reply (a frozen
dataclass: ``reply.slope``), or raises :class:`ApiError` with the server's sentence. One DEALER socket; each request waits at most ``timeout`` seconds.

A run reachable from other hosts takes only signed requests (:mod:`protocol.auth`): the client
signs with the key file the run file names, or ``key_file`` (a copy of it on another machine),
and checks the signature of every reply. A head path file is read here and sent as its poses.
"""

from __future__ import annotations

import base64
import itertools
import os
from pathlib import Path

import numpy as np
import zmq

from protocol import api as A
from protocol import auth, codec
from protocol.addresses import RUN_FILE, RunInfo, newest_run, pid_alive
from protocol.envelope import ProtocolError, from_json, to_json
from protocol.head_path import BUILTIN, read_rows


class ApiError(RuntimeError):
    """The server answered with status error, or did not answer, or the request was refused
    before it was sent (a field its type does not accept)."""


def _built(cls, *args, **kwargs):
    """The request ``cls(*args, **kwargs)``; its own check's sentence as an ApiError."""
    try:
        return cls(*args, **kwargs)
    except ProtocolError as exc:
        raise ApiError(str(exc)) from None


def _floats(values) -> list:
    return [float(v) for v in values]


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
    def __init__(
        self,
        run: str | RunInfo | None = None,
        *,
        endpoint: str | None = None,
        timeout: float = 20.0,
        key_file: str | os.PathLike | None = None,
    ):
        if endpoint is None:
            info = run if isinstance(run, RunInfo) else (_read_run(run) if run else newest_run())
            if info is None:
                raise ApiError("no running pcvr found (start one with `pcvr run` or `pcvr demo`).")
            if not isinstance(run, RunInfo) and run and info.launcher_pid and not pid_alive(info.launcher_pid):
                raise ApiError(
                    f"the run in {info.run_dir} has stopped (its launcher, pid {info.launcher_pid}, is gone)."
                )
            endpoint = info.addresses["api"]
            self.info = info
        else:
            self.info = None
        if key_file is None and self.info is not None and self.info.key_file:
            key_file = self.info.key_file
        self.key_file = os.path.expanduser(str(key_file)) if key_file else None
        try:
            self.key = auth.read_key_file(self.key_file) if self.key_file else None
        except auth.AuthError as exc:
            raise ApiError(str(exc)) from None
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
            raise ApiError(
                f"cannot connect to the API endpoint {endpoint!r} ({str(exc.strerror).split(' (addr=')[0]}; "
                "e.g. tcp://127.0.0.1:5555 or ipc:///path/api.sock)."
            ) from None
        self._ids = itertools.count(1)

    def request(self, msg, timeout: float | None = None):
        """Send the request ``msg`` (a :mod:`protocol.api` request) and return its typed reply."""
        rid = f"c{next(self._ids)}"
        self.send_payload(to_json(codec.envelope(msg, sender="client", id=rid)))
        wait = timeout or self.timeout
        while True:
            if not self.sock.poll(wait * 1000):
                raise ApiError(f"no reply to {msg.TYPE!r} from {self.endpoint} within {wait:.0f} s.")
            try:
                env = self._received()
            except ProtocolError as exc:
                raise ApiError(str(exc)) from None
            if env.id == rid:
                break
        try:
            reply = codec.decode(env)
        except ProtocolError as exc:
            raise ApiError(f"the reply to {msg.TYPE!r} could not be read: {exc}") from None
        if isinstance(reply, codec.Failed):
            raise ApiError(reply.error)
        if reply is None:
            raise ApiError(f"the reply to {msg.TYPE!r} has a type this client does not know ({env.type!r}).")
        return reply

    def send_payload(self, payload: bytes) -> None:
        """Send one request's JSON bytes, signed when this client has a key."""
        self.sock.send_multipart(auth.sign(self.key, payload) if self.key else [payload])

    def _received(self):
        """The next reply's envelope. With a key, a reply must be signed with it, but for an error
        reply (the sentence of a refused request, which the server could not sign for us)."""
        _, signed, payload = auth.split(self.sock.recv_multipart())
        env = from_json(payload)
        if self.key and env.ok and (signed is None or not auth.signature_matches(self.key, signed, payload)):
            raise ProtocolError(
                f"a reply from {self.endpoint} is not signed with this client's key "
                "(a run bound to loopback or ipc takes no key: drop --key-file)."
            )
        return env

    def raw(self, payload: bytes, timeout: float | None = None) -> dict:
        """Send arbitrary bytes (tests of malformed requests); returns the reply envelope as a dict."""
        self.send_payload(payload)
        if not self.sock.poll((timeout or self.timeout) * 1000):
            raise ApiError("no reply")
        return self._received().to_dict()

    # ---- the API: each method builds its request of protocol.api (its fields and defaults) -------
    def status(self) -> A.StatusReply:
        return self.request(A.StatusRequest())

    def config_get(self, key: str | None = None) -> A.ConfigGetReply:
        return self.request(A.ConfigGet(key))

    def config_set(self, key: str | dict, value=None) -> A.ConfigSetReply:
        return self.request(_built(A.ConfigSet, key if isinstance(key, dict) else {key: value}))

    def pose(self, position, yaw: float = 0.0, pitch: float = 0.0) -> A.PoseSetReply:
        return self.request(_built(A.PoseSet, list(position), yaw, pitch))

    def path_play(self, path: str = "orbit", **options) -> A.PathPlayReply:
        """A built-in head path, or a JSON/CSV file read here and sent as its poses. ``options``:
        ``speed``, ``loop`` (:class:`protocol.api.PathPlay`)."""
        path = str(path)
        if path not in BUILTIN and "keys" not in options and os.path.isfile(path):
            try:
                options["keys"] = read_rows(path)
            except ValueError as exc:
                raise ApiError(str(exc)) from None
            path = os.path.basename(path)
        return self.request(_built(A.PathPlay, path, **options))

    def stats(self, frames: int = 90, past: bool = False) -> A.StatsReply:
        """Summary of the next ``frames`` frames (or, with ``past``, of the last ones already seen)."""
        return self.request(_built(A.StatsRequest, frames, past), timeout=max(self.timeout, 15 + frames / 10))

    def screenshot(self, eye: str = "left", path: str | Path | None = None) -> bytes:
        png = base64.b64decode(self.request(_built(A.ScreenshotRequest, eye)).png_base64)
        if path is not None:
            Path(path).write_bytes(png)
        return png

    def send_input(self, kind: str, code: str, value=()) -> A.InputReply:
        return self.request(A.InputRequest(kind, code, list(value)))

    # ---- measuring, transforms, navigation (answered by the interaction service) ---------------
    def pick(self, xyz, **options) -> A.MeasurePickReply:
        """Snap a world (or scene) coordinate to the nearest data point. ``options``: ``cloud``,
        ``frame``, ``radius``, ``scope`` (:class:`protocol.api.MeasurePick`)."""
        return self.request(A.MeasurePick(_floats(xyz), **options))

    def pick_ray(self, origin, direction, **options) -> A.MeasureRayReply:
        """The first data point along a ray. ``options``: ``frame``, ``radius``, ``radius_px``,
        ``scope``, ``cloud`` (:class:`protocol.api.MeasureRay`)."""
        return self.request(A.MeasureRay(_floats(origin), _floats(direction), **options))

    def measure(self, a, b) -> A.MeasureDistanceReply:
        """Distance from picked point ``a`` to ``b`` (ids, or the replies of :meth:`pick`)."""
        ref = lambda p: p.id if isinstance(p, (A.MeasurePickReply, A.MeasureRayReply)) else str(p)
        return self.request(A.MeasureDistance(ref(a), ref(b)))

    def measurements(self) -> A.MeasureListReply:
        """Every picked point and measurement of the run."""
        return self.request(A.MeasureList())

    def measure_clear(self) -> A.MeasureClearReply:
        return self.request(A.MeasureClear())

    def transform(self, cloud: int = 0, *, pivot=None, matrix=None, **options) -> A.TransformReply:
        """Scale and/or rotate a cloud about its centre (or ``pivot``, scene). ``options``:
        ``scale``, ``rotate_z``, ``reset`` (:class:`protocol.api.TransformRequest`)."""
        return self.request(
            A.TransformRequest(
                int(cloud),
                pivot=None if pivot is None else _floats(pivot),
                matrix=None if matrix is None else _floats(np.ravel(matrix)),
                **options,
            )
        )

    def navigate(self, *, translate=None, teleport=None, **options) -> A.NavigateReply:
        """Move the rig (any HMD): by ``translate``, turn by ``yaw``, put the head at ``teleport``."""
        return self.request(
            A.NavigateRequest(
                translate=None if translate is None else _floats(translate),
                teleport=None if teleport is None else _floats(teleport),
                **options,
            )
        )

    def shutdown(self) -> A.ShutdownReply:
        return self.request(A.ShutdownRequest())

    def close(self) -> None:
        self.sock.close(0)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
