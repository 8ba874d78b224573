"""The loader as a real process on a dataset served over HTTP on loopback, with the test playing
launcher, lod and render: a stalled or dropped connection is retried with backoff while the loader
keeps beating and loading what it can, and an object that turns 403 costs only its nodes."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import zmq

from protocol import codec, shm
from protocol import messages as M
from protocol.addresses import RunInfo, make_addresses
from protocol.block_cache import BlockCache
from protocol.dataset import open_dataset
from protocol.point_layout import SlotLayout
from services.runtime.transport import recv, send
from tests.storage_servers import http_server, small_dataset  # noqa: F401

ROOT = Path(__file__).resolve().parents[3]
SECRET = "pcvr-loader-secret-1a2b3c4d"


@pytest.fixture
def built(small_dataset):
    return small_dataset


@pytest.fixture
def remote_loader(tmp_path, http_server, built):
    local = built
    url = http_server.upload(local, "vol.pcvr")
    cache_dir = tmp_path / "cache"
    with open_dataset(url, BlockCache(cache_dir)) as ds:  # footers cached, as after an earlier run
        prefix = f"pcvr_rtest{os.getpid()}_"
        spec = shm.PoolSpec.for_budget(prefix + "pool", 8 << 20, int(ds.nodes.own_count.max()))
    pool = shm.Pool.create(spec)
    info = RunInfo(
        "t", str(tmp_path), make_addresses(tmp_path), [url], prefix, spec.to_dict(), launcher_pid=os.getpid()
    )
    info.write()
    ctx = zmq.Context.instance()
    socks = {}
    for name, kind in (("render_in", zmq.PULL), ("control", zmq.PUB), ("launcher_in", zmq.PULL)):
        socks[name] = ctx.socket(kind)
        socks[name].bind(info.addresses[name])
    out = ctx.socket(zmq.PUSH)
    out.connect(info.addresses["loader_in"])
    env = dict(os.environ, PCVR_CACHE_DIR=str(cache_dir), PCVR_HTTP_TIMEOUT="1.0", AWS_SECRET_ACCESS_KEY=SECRET)
    log = open(tmp_path / "loader.log", "wb")
    proc = subprocess.Popen(
        [sys.executable, "-m", "services.loader.service", "--run-dir", str(tmp_path)],
        cwd=ROOT,
        env=env,
        stderr=log,
        stdout=log,
    )
    local_ds = open_dataset(local)
    try:
        yield {
            "server": http_server,
            "socks": socks,
            "out": out,
            "pool": pool,
            "ds": local_ds,
            "log": tmp_path / "loader.log",
        }
    finally:
        proc.kill()
        proc.wait()
        log.close()
        local_ds.close()
        pool.close()
        shm.unlink_prefix(prefix)
        ctx.destroy(linger=0)


def _started(socks) -> None:
    """Wait for the loader's hello (its start imports take a few seconds on a busy machine)."""
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        if socks["render_in"].poll(100):
            env = recv(socks["render_in"])
            if env is not None and env.type == "loader_hello":
                return
    raise AssertionError("the loader did not start")


def _collect(socks, until, deadline_s: float):
    """(node_ready messages, heartbeat arrival times, last loader counters) until ``until(ready)``."""
    ready, beats, counters = [], [], {}
    poller = zmq.Poller()
    for name in ("render_in", "launcher_in"):
        poller.register(socks[name], zmq.POLLIN)
    deadline = time.monotonic() + deadline_s
    while time.monotonic() < deadline and not until(ready):
        for sock, _ in poller.poll(50):
            env = recv(sock)
            if env is None:
                continue
            if env.type == "node_ready":
                ready.append(codec.decode(env))
            elif env.type == "heartbeat":
                hb = codec.decode(env)
                if hb.service == "loader":
                    beats.append(time.monotonic())
                    counters = hb.counters
    return ready, beats, counters


def test_stalled_and_dropped_fetches_are_retried_while_the_loader_keeps_beating(remote_loader):
    server, socks, ds = remote_loader["server"], remote_loader["socks"], remote_loader["ds"]
    _started(socks)
    beats = []
    faulty_until = time.monotonic() + 3.0
    calls = {"n": 0}

    def fault(method, path):
        if "/points/" not in path or time.monotonic() > faulty_until:
            return None
        calls["n"] += 1
        return ("stall", 2.0) if calls["n"] % 2 else "drop"

    server.fault = fault
    nodes = list(range(len(ds.nodes)))
    n = np.asarray(nodes, np.int32)
    t0 = time.monotonic()
    ready = []
    out = remote_loader["out"]
    while time.monotonic() - t0 < 30 and {m.node for m in ready} != set(nodes):  # lod repeats its request
        send(out, M.LoadRequest(1, np.zeros(len(n), np.int32).tobytes(), n.tobytes(), "rgb"), sender="lod")
        got, more_beats, _ = _collect(socks, lambda r: False, 0.5)
        ready += got
        beats += more_beats
        if got:  # render copied them
            send(out, M.SlotRelease(got[0].epoch, [[m.slot, m.gen] for m in got]), sender="render")
    assert {m.node for m in ready} == set(nodes), "every node arrives once the server serves again"
    _, _, counters = _collect(socks, lambda r: False, 1.0)
    assert calls["n"] > 0 and counters["retries"] > 0
    during = [b for b in beats if t0 <= b <= faulty_until]
    # beating through the stalls (every 0.5 s): a read on the loop would wait out 1 s timeouts
    assert len(during) >= 4 and max(np.diff(during)) < 1.2
    m = next(m for m in ready if m.node == nodes[-1])
    pos, _ = SlotLayout(m.layout, m.count).views(remote_loader["pool"].slot(m.slot))
    assert m.count == ds.nodes.own_count[m.node]
    log = remote_loader["log"].read_text()
    assert "again in" in log and SECRET not in log


def test_an_object_that_turns_forbidden_costs_only_its_nodes(remote_loader):
    server, socks, ds = remote_loader["server"], remote_loader["socks"], remote_loader["ds"]
    _started(socks)
    forbidden = ds.meta.point_files[1]
    server.fault = lambda method, path: 403 if path.endswith(forbidden) else None
    lost = {int(i) for i in np.flatnonzero(ds.nodes.file == 1)}
    nodes = list(range(len(ds.nodes)))
    n = np.asarray(nodes, np.int32)
    send(remote_loader["out"], M.LoadRequest(1, np.zeros(len(n), np.int32).tobytes(), n.tobytes(), "rgb"), sender="lod")
    want = set(nodes) - lost
    ready, _, counters = _collect(socks, lambda r: want <= {m.node for m in r}, 20)
    assert want <= {m.node for m in ready} and not lost & {m.node for m in ready}
    _, _, counters = _collect(socks, lambda r: False, 1.0)
    assert counters["bad_nodes"] == len(lost)
    assert any(f"{forbidden}: access denied (HTTP 403)" in why for why in counters["bad_why"])
