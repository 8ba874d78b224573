"""The interaction service: its transforms reach the run dir when a kill would otherwise lose them,
and as a real process it skips malformed messages."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import zmq

from protocol import api as A
from protocol import messages as M
from protocol.addresses import RunInfo, make_addresses
from protocol.envelope import make
from services.interaction.bindings import map_event
from services.runtime.transport import recv, send, send_envelope

ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    laspy = pytest.importorskip("laspy")
    from services.loader.build import build_dataset

    d = tmp_path_factory.mktemp("ia")
    rng = np.random.default_rng(3)
    ints = rng.integers(0, 20_000, (3000, 3))
    hdr = laspy.LasHeader(point_format=3, version="1.2")
    hdr.offsets, hdr.scales = np.zeros(3), np.array([0.001] * 3)
    las = laspy.LasData(hdr)
    las.X, las.Y, las.Z = ints[:, 0], ints[:, 1], ints[:, 2]
    las.write(str(d / "c.las"))
    build_dataset([str(d / "c.las")], str(d / "c.pcvr"), leaf_size=500)
    return str(d / "c.pcvr")


def _run_dir(tmp_path, dataset) -> RunInfo:
    info = RunInfo(
        "t", str(tmp_path), make_addresses(tmp_path), [dataset], f"pcvr_iatest{os.getpid()}_", launcher_pid=os.getpid()
    )
    info.write()
    return info


def _saved(tmp_path) -> np.ndarray:
    """What a restarted service would load: the run dir's file, read afresh (no flush, no close)."""
    return np.asarray(json.loads((tmp_path / "interaction.json").read_text())["models"]["0"]).reshape(4, 4)


def _press(svc, ev):
    """An input event through the bindings into the service's local actions (what handle does)."""
    for action in map_event(ev, svc.config, svc.step, svc.grip):
        svc.local(action)


def test_a_one_off_transform_is_saved_at_once_a_drag_stream_throttled(tmp_path, dataset):
    from services.interaction.service import Interaction

    _run_dir(tmp_path, dataset)
    svc = Interaction(str(tmp_path))
    try:
        key = lambda k: M.InputEvent("keyboard", "key", k, [1.0])
        _press(svc, key("]"))
        first = svc.scene.models[0].copy()
        _press(svc, key("]"))  # within 0.5 s of the last save: killed right after
        assert not np.array_equal(svc.scene.models[0], first)
        assert np.array_equal(_saved(tmp_path), svc.scene.models[0])
        _press(svc, key("="))
        assert np.array_equal(_saved(tmp_path), svc.scene.models[0])
        out = svc.transform(A.TransformRequest(0, rotate_z=30.0))  # the API's transform
        assert np.array_equal(_saved(tmp_path), svc.scene.models[0])
        assert out.matrix == svc.scene.models[0].ravel().tolist()
        # a drag is many transforms a second: saved at most twice a second, and on close
        _press(svc, M.InputEvent("keyboard", "key", "g", [1.0]))
        svc.scene.models_saved = time.monotonic()  # as if a save had just happened
        drag = M.InputEvent("mouse", "move", "look", [8.0, 0.0])
        _press(svc, drag)
        _press(svc, drag)
        assert not np.array_equal(_saved(tmp_path), svc.scene.models[0])
        svc.scene.save_models(force=True)
        assert np.array_equal(_saved(tmp_path), svc.scene.models[0])
    finally:
        svc.close()


def test_malformed_messages_are_skipped_and_the_process_keeps_answering(tmp_path, dataset):
    info = _run_dir(tmp_path, dataset)
    ctx = zmq.Context.instance()
    a = info.addresses
    control = ctx.socket(zmq.PUB)
    control.bind(a["control"])
    launcher_in = ctx.socket(zmq.PULL)
    launcher_in.bind(a["launcher_in"])
    render_pub = ctx.socket(zmq.PUB)
    render_pub.bind(a["render_pub"])
    proc = subprocess.Popen(
        [sys.executable, "-m", "services.interaction.service", "--run-dir", str(tmp_path)], cwd=ROOT
    )

    def ask(seq, timeout=20.0):
        """measure_list over control, as the launcher relays it; the reply, or None."""
        deadline = time.monotonic() + timeout
        sent = 0.0
        while time.monotonic() < deadline:
            if time.monotonic() - sent > 0.5:  # PUB/SUB: repeat until the service has subscribed
                send(control, A.MeasureList(), sender="launcher", id=f"q{seq}")
                sent = time.monotonic()
            if launcher_in.poll(50):
                env = recv(launcher_in)
                if env and env.type == A.MeasureListReply.TYPE and env.id == f"q{seq}":
                    return env
        return None

    try:
        assert ask(1) is not None, "the service did not answer"
        bad = [
            (render_pub, make("input", {"source": "keyboard", "kind": "key"})),  # no code
            (render_pub, make("input", {"source": "mouse", "kind": "move", "code": "look", "value": ["x", 1]})),
            (render_pub, make("resident", {"frame": 1, "keys": b"\1" * 7})),  # cut uint64
            (render_pub, make("pose", {"frame": 2, "head": []})),
            (control, make("input", {"source": "api", "kind": 3, "code": "w"})),
            (control, make("measure_pick", {"cloud": 0})),  # no xyz
            (control, make("config", {"values": {"budget": "lots"}, "seq": 9, "changed": ["budget"]})),
        ]
        for _ in range(3):
            for sock, env in bad:
                send_envelope(sock, env)
            time.sleep(0.1)
        time.sleep(0.3)
        assert proc.poll() is None, "interaction died on a malformed message"
        assert ask(2) is not None and proc.poll() is None
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        ctx.destroy(linger=0)
