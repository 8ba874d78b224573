"""The loader as a real process on real sockets and shared memory, with the test playing lod and render."""

import os
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
import zmq

from protocol import codec, shm
from protocol import messages as M
from protocol.addresses import RunInfo, make_addresses
from protocol.dataset import open_dataset
from protocol.point_layout import SlotLayout
from services.runtime.transport import recv, send, send_envelope

ROOT = Path(__file__).resolve().parents[3]


@contextmanager
def loader_process(tmp_path, prefix: str, spec_for):
    """The loader as a real process on the vol_total sample (leaf size 5000), its pool made by
    ``spec_for(dataset, name)``, with the launcher's ends bound and the test's lod/render ends."""
    from services.loader.build import build_dataset

    ds_path = tmp_path / "vol.pcvr"
    build_dataset([str(ROOT / "data" / "vol_total.laz")], str(ds_path), leaf_size=5000)
    with open_dataset(ds_path) as ds:
        spec = spec_for(ds, prefix + "pool")
    pool = shm.Pool.create(spec)
    info = RunInfo(
        "t", str(tmp_path), make_addresses(tmp_path), [str(ds_path)], prefix, spec.to_dict(), launcher_pid=os.getpid()
    )
    info.write()
    ctx = zmq.Context.instance()
    inbox = ctx.socket(zmq.PULL)
    inbox.bind(info.addresses["render_in"])
    ends = {}
    for name in ("control", "launcher_in"):  # the launcher's ends, so the loader's connects succeed
        ends[name] = ctx.socket(zmq.PUB if name == "control" else zmq.PULL)
        ends[name].bind(info.addresses[name])
    out = ctx.socket(zmq.PUSH)
    out.connect(info.addresses["loader_in"])
    proc = subprocess.Popen([sys.executable, "-m", "services.loader.service", "--run-dir", str(tmp_path)], cwd=ROOT)
    ds = open_dataset(ds_path)
    try:
        yield {"pool": pool, "in": inbox, "out": out, "ds": ds, "spec": spec, "proc": proc, "control": ends["control"]}
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        ds.close()
        pool.close()
        shm.unlink_prefix(prefix)
        ctx.destroy(linger=0)


@pytest.fixture
def loader(tmp_path):
    with loader_process(
        tmp_path,
        f"pcvr_ltest{os.getpid()}_",
        lambda ds, name: shm.PoolSpec.for_budget(name, 8 << 20, int(ds.nodes.own_count.max())),
    ) as ld:
        yield ld


def wait_for(sock, mtype, timeout=20.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if sock.poll(100):
            env = recv(sock)
            if env and env.type == mtype:
                return codec.decode(env)
    raise AssertionError(f"no {mtype}")


def request(out, nodes, scheme="rgb", seq=1):
    n = np.asarray(nodes, np.int32)
    send(out, M.LoadRequest(seq, np.zeros(len(n), np.int32).tobytes(), n.tobytes(), scheme), sender="lod")


def test_loads_into_slots_drops_stale_requests_and_reannounces_cached(loader):
    hello = wait_for(loader["in"], "loader_hello")
    assert hello.slots == loader["spec"].slots
    ds = loader["ds"]
    everything = list(range(len(ds.nodes)))
    request(loader["out"], everything, seq=1)
    request(loader["out"], [5], seq=2)  # replaces: the rest is no longer wanted
    got = []
    deadline = time.monotonic() + 20
    while 5 not in [m.node for m in got] and time.monotonic() < deadline:
        got.append(wait_for(loader["in"], "node_ready"))
    time.sleep(0.5)
    while loader["in"].poll(100):
        env = recv(loader["in"])
        if env.type == "node_ready":
            got.append(codec.decode(env))
    assert len(got) < len(everything) // 2, "stale requests were not dropped"
    m = next(m for m in got if m.node == 5)
    assert m.count == ds.nodes.own_count[5] and m.layout == "rgba8" and m.gen == int(loader["pool"].gen[m.slot])
    pos, attr = SlotLayout(m.layout, m.count).views(loader["pool"].slot(m.slot))
    assert np.abs(pos + np.asarray(m.origin) - ds.node_xyz_world(5)).max() < 1e-3
    assert m.requested_ts > 0 and m.read_ms >= 0
    # released, then asked for again later: announced from the cached slot, same bytes, no read
    send(loader["out"], M.SlotRelease(m.epoch, [[g.slot, g.gen] for g in got]), sender="render")
    time.sleep(0.7)
    request(loader["out"], [5], seq=3)
    again = wait_for(loader["in"], "node_ready")
    assert (again.node, again.slot, again.gen) == (5, m.slot, m.gen)
    # another colour scheme is another layout: read again, only the columns it needs
    request(loader["out"], [5], scheme="elevation", seq=4)
    el = wait_for(loader["in"], "node_ready")
    assert el.layout == "none" and el.slot != m.slot and el.nbytes == SlotLayout("none", m.count).nbytes


def test_a_malformed_message_is_skipped_and_the_loader_keeps_answering(loader):
    """A load_request without its nodes field (ProtocolError) and one whose int32 array is cut
    (a cut array) are logged and skipped: the same process still loads the next request."""
    from protocol.envelope import make

    wait_for(loader["in"], "loader_hello")
    send_envelope(loader["out"], make("load_request", {"seq": 1, "clouds": b""}, sender="lod"))
    send_envelope(
        loader["out"], make("load_request", {"seq": 2, "clouds": b"\0" * 5, "nodes": b"\0" * 5}, sender="lod")
    )
    send_envelope(loader["out"], make("load_request", {"seq": "x", "clouds": 3, "nodes": b""}, sender="lod"))
    time.sleep(0.5)
    assert loader["proc"].poll() is None, "the loader died on a malformed message"
    request(loader["out"], [5], seq=3)
    m = wait_for(loader["in"], "node_ready")
    assert m.node == 5 and loader["proc"].poll() is None


def test_a_malformed_control_message_is_skipped(loader):
    """The launcher's control socket goes through the same filter (services.runtime.inbox) as the others:
    a config without its values and a stop with a number for a target do not end the process."""
    from protocol.envelope import make

    wait_for(loader["in"], "loader_hello")
    for _ in range(10):  # PUB/SUB: repeat until the subscriber has joined
        send_envelope(loader["control"], make("config", {"seq": 7}, sender="launcher"))
        send_envelope(loader["control"], make("stop", {"target": 3}, sender="launcher"))
        time.sleep(0.05)
    time.sleep(0.5)
    assert loader["proc"].poll() is None, "the loader died on a malformed control message"
    request(loader["out"], [4], seq=9)
    assert wait_for(loader["in"], "node_ready").node == 4
