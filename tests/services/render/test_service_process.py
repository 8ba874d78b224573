"""Render as a real process on real sockets (simulated HMD on EGL), the test playing launcher, lod,
loader and interaction: one malformed message is one warning line, never the end of render."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zmq

from protocol import codec, shm
from protocol.addresses import RunInfo, make_addresses
from protocol.envelope import make
from services.runtime.transport import recv, send_envelope

ROOT = Path(__file__).resolve().parents[3]
pytest.importorskip("moderngl")


@pytest.fixture
def render(tmp_path):
    prefix = f"pcvr_rtest{os.getpid()}_"
    spec = shm.PoolSpec.for_budget(prefix + "pool", 1 << 20, 1000)
    pool = shm.Pool.create(spec)
    info = RunInfo(
        "t",
        str(tmp_path),
        make_addresses(tmp_path),
        [],
        prefix,
        spec.to_dict(),
        launcher_pid=os.getpid(),
        hmd="simulated",
        options={"scale": 0.05, "pipeline": "simple"},
        scene={
            "models": [[1.0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 1.0]],
            "bbox_min": [0, 0, 0],
            "bbox_max": [10, 10, 5],
        },
    )
    info.write()
    ctx = zmq.Context.instance()
    ends = {}
    for name, kind in (
        ("control", zmq.PUB),
        ("launcher_in", zmq.PULL),
        ("lod_pub", zmq.PUB),
        ("interaction_pub", zmq.PUB),
        ("loader_in", zmq.PULL),
    ):
        ends[name] = ctx.socket(kind)
        ends[name].bind(info.addresses[name])
    log = open(tmp_path / "render.log", "wb")
    proc = subprocess.Popen(
        [sys.executable, "-m", "services.render.service", "--run-dir", str(tmp_path)], cwd=ROOT, stderr=log
    )
    frames = ctx.socket(zmq.SUB)
    frames.setsockopt(zmq.SUBSCRIBE, b"")
    frames.connect(info.addresses["render_pub"])
    inbox = ctx.socket(zmq.PUSH)
    inbox.connect(info.addresses["render_in"])
    try:
        yield {"proc": proc, "ends": ends, "frames": frames, "inbox": inbox, "log": tmp_path / "render.log"}
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        log.close()
        pool.close()
        shm.unlink_prefix(prefix)
        ctx.destroy(linger=0)


def newest_frame(sock, timeout=30.0) -> int:
    """The frame number of the newest frame_stats render publishes within ``timeout``."""
    deadline = time.monotonic() + timeout
    frame = -1
    while time.monotonic() < deadline:
        if sock.poll(100):
            while sock.poll(0):
                env = recv(sock)
                if env is not None and env.type == "frame_stats":
                    frame = max(frame, codec.decode(env).frame)
            if frame >= 0:
                return frame
    raise AssertionError("render published no frames")


def test_malformed_messages_are_skipped_and_render_keeps_drawing(render):
    f0 = newest_frame(render["frames"])
    lod, inter = render["ends"]["lod_pub"], render["ends"]["interaction_pub"]
    for _ in range(3):  # a PUB drops what it sends before the SUB's subscription arrived: repeat
        send_envelope(
            lod, make("draw_list", {"frame": 1, "pose_ts": 0.0, "clouds": b"", "nodes": b"", "budget": 1}, sender="lod")
        )
        send_envelope(
            lod,
            make(
                "draw_list",
                {"frame": 2, "pose_ts": 0.0, "clouds": b"\0" * 4, "nodes": b"", "sizes": b"\0" * 4, "budget": 1},
                sender="lod",
            ),
        )
        send_envelope(
            inter, make("cloud_model", {"cloud": 0, "matrix": b"\0" * 96}, sender="interaction")
        )  # 12 numbers
        send_envelope(inter, make("rig_move", {"translate": "up", "yaw": "x"}, sender="interaction"))
        send_envelope(render["inbox"], make("node_ready", {"epoch": 1, "slot": 0}, sender="loader"))
        send_envelope(
            render["inbox"],
            make(
                "node_ready",
                {
                    "epoch": 1,
                    "slot": 10**9,
                    "cloud": 0,
                    "node": 1,
                    "count": 5,
                    "layout": "rgba8",
                    "scheme": "rgb",
                    "origin": [0, 0, 0],
                    "depth": 0,
                    "nbytes": 5,
                },
                sender="loader",
            ),
        )
        time.sleep(0.3)
    f1 = newest_frame(render["frames"])
    time.sleep(0.5)
    f2 = newest_frame(render["frames"])
    assert render["proc"].poll() is None, render["log"].read_text()[-3000:]
    assert f2 > f1 > f0
    text = render["log"].read_text()
    assert "Traceback" not in text, text[-3000:]
    for what in ("'draw_list'", "'cloud_model'", "'rig_move'", "'node_ready'"):
        assert what in text and "skipped" in text, (what, text[-3000:])


def test_frame_stats_carry_the_refresh_period_lod_places_its_setpoint_by(render):
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        if render["frames"].poll(100):
            env = recv(render["frames"])
            if env is not None and env.type == "frame_stats":
                assert codec.decode(env).vsync_ms == pytest.approx(1000 / 90)  # the simulated Vive
                return
    raise AssertionError("render published no frames")
