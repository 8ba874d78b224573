"""The launcher survives malformed messages from its services, and cleans up when it cannot start.

A real :class:`Launcher` (its real sockets, its pool) driven in-process: heartbeats, command
replies and actions that are malformed are each one warning line; the API still answers status.
"""

from __future__ import annotations

import json
import os
import subprocess
import time

import numpy as np
import pytest
import zmq

from protocol import api as A
from protocol import shm
from protocol.envelope import make
from services.runtime.transport import send_envelope


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    from services.loader.build import build_dataset

    d = tmp_path_factory.mktemp("ds")
    xyz = d / "tiny.xyz"
    np.savetxt(xyz, np.random.default_rng(1).uniform(0, 10, (2000, 3)), fmt="%.3f")
    out = d / "tiny.pcvr"
    build_dataset([str(xyz)], str(out), quiet=True)
    return str(out)


def _ask(launcher, req, body=None, rid="1", timeout=5.0):
    launcher._test_req.send(json.dumps({"type": req, "id": rid, "body": body or {}}).encode())
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        launcher._pump()
        if launcher._test_req.poll(10):
            return json.loads(launcher._test_req.recv())
    raise AssertionError(f"no answer to {req}")


@pytest.fixture
def launcher(dataset, tmp_path):
    from services.launcher.launcher import Launcher

    L = Launcher([dataset], base=str(tmp_path / "runs"), memory="8M", console=False)
    a = L.info.addresses
    ctx = zmq.Context.instance()
    push = ctx.socket(zmq.PUSH)
    push.setsockopt(zmq.LINGER, 0)
    push.connect(a["launcher_in"])
    pub = ctx.socket(zmq.PUB)
    pub.setsockopt(zmq.LINGER, 0)
    pub.bind(a["interaction_pub"])  # no interaction here
    req = ctx.socket(zmq.REQ)
    req.setsockopt(zmq.LINGER, 0)
    req.connect(a["api"])
    rpub = ctx.socket(zmq.PUB)
    rpub.setsockopt(zmq.LINGER, 0)
    rpub.bind(a["render_pub"])  # no render here
    L._test_push, L._test_pub, L._test_req, L._test_rpub = push, pub, req, rpub
    sleeper = subprocess.Popen(["sleep", "60"])
    L.sup.children["render"].proc = sleeper  # stands in for render: a live process with a pid
    time.sleep(0.3)  # SUB joins
    yield L
    sleeper.kill()
    sleeper.wait()
    for s in (push, pub, req, rpub):
        s.close(0)
    L.sup.children["render"].proc = None
    L.shutdown()


def _pump_for(L, secs=0.3):
    end = time.monotonic() + secs
    while time.monotonic() < end:
        L._pump()
        time.sleep(0.01)


def test_malformed_heartbeat_interaction_message_and_service_reply_leave_the_launcher_serving(launcher):
    L = launcher
    render = L.sup.children["render"]
    send_envelope(L._test_push, make("heartbeat", {"service": "render", "state": "x"}))  # no pid
    send_envelope(L._test_push, make("heartbeat", {"service": "render", "pid": "many"}))  # pid not an int
    send_envelope(L._test_push, make("heartbeat", {"service": ["render"], "pid": render.pid}))  # service not a str
    send_envelope(L._test_push, make("eye_image", {"width": "wide", "height": 2, "frame": 1, "rgba": b""}, id="cmd-x"))
    send_envelope(L._test_pub, make("config_change", {"values": 3}))  # values no object
    send_envelope(L._test_pub, make("shutdown_asked", {"source": 7}))  # source not a str
    _pump_for(L)
    assert _ask(L, "status")["status"] == "ok"
    # a screenshot whose reply carries a cut image: the request gets an error, the launcher goes on
    send_envelope(L._test_push, make("heartbeat", {"service": "render", "pid": render.pid, "state": "ok"}))
    _pump_for(L)
    assert render.ready
    L._test_req.send(json.dumps({"type": "screenshot", "id": "s1", "body": {"eye": "left"}}).encode())
    _pump_for(L)
    (cid,) = list(L.relay.held)
    send_envelope(
        L._test_push, make("eye_image", {"rgba": b"xx", "width": 64, "height": 64, "frame": 1}, id=cid, status="ok")
    )
    deadline = time.monotonic() + 5
    while not L._test_req.poll(10) and time.monotonic() < deadline:
        L._pump()
    answer = json.loads(L._test_req.recv())
    assert answer["status"] == "error" and "could not be read" in answer["error"]
    assert _ask(L, "status", rid="2")["status"] == "ok"
    assert not L.stopping


def test_a_bug_in_a_request_handler_is_an_error_reply_and_the_launcher_serves_on(launcher, monkeypatch):
    from services.launcher import api

    def broken(_launcher, _request, _msg):
        raise ZeroDivisionError("a bug")

    monkeypatch.setitem(api.HANDLERS, A.StatusRequest, broken)
    answer = _ask(launcher, "status", rid="b1")
    assert answer["status"] == "error" and "ZeroDivisionError: a bug" in answer["error"]
    assert answer["error"].endswith("see pcvr.log.")
    monkeypatch.undo()
    assert _ask(launcher, "status", rid="b2")["status"] == "ok"
    # a handler that answered and then failed: no second answer (it would be the next request's)
    sent = []
    real_answer = api.answer

    def counted(sock, request, msg=None, error=None):
        sent.append(error or msg)
        real_answer(sock, request, msg, error)

    def answers_then_fails(L, request, msg):
        api.answer(L.api, request, A.InputReply(True))
        raise ValueError("after the answer")

    monkeypatch.setattr(api, "answer", counted)
    monkeypatch.setitem(api.HANDLERS, A.StatusRequest, answers_then_fails)
    assert _ask(launcher, "status", rid="b4")["body"] == {"sent": True}
    assert sent == [A.InputReply(True)]
    monkeypatch.undo()
    assert _ask(launcher, "status", rid="b5")["status"] == "ok"
    assert _ask(launcher, "config_get", {"key": "budget"}, rid="b3")["status"] == "ok"
    assert not launcher.stopping


@pytest.mark.parametrize("where", ["pool", "sockets", "logging", "supervisor"])
def test_ctrl_c_at_any_step_of_the_set_up_leaves_nothing(dataset, tmp_path, monkeypatch, where):
    """Ctrl-C while the pool reserves its pages (posix_fallocate: seconds for a big pool), while the
    sockets bind, as logging starts, or right after the pool exists: no segment, no socket file,
    no run directory."""
    from services.launcher import launcher as launcher_mod

    made = []
    real_create = shm.Pool.create

    def create(spec):
        made.append(spec.name)
        return real_create(spec)

    def interrupt(*_a, **_k):
        raise KeyboardInterrupt

    monkeypatch.setattr(shm.Pool, "create", staticmethod(create))
    if where == "pool":
        monkeypatch.setattr(os, "posix_fallocate", interrupt)
    elif where == "sockets":
        monkeypatch.setattr(launcher_mod.Launcher, "_sockets", interrupt)
    elif where == "logging":
        monkeypatch.setattr(launcher_mod, "setup_logging", interrupt)
    else:

        def after_the_pool(*_a, **_k):
            assert shm.segments(made[0]) == [made[0]]  # the pool exists at this moment
            raise KeyboardInterrupt

        monkeypatch.setattr(launcher_mod, "Supervisor", after_the_pool)
    base = tmp_path / "runs"
    with pytest.raises(KeyboardInterrupt):
        launcher_mod.Launcher([dataset], base=str(base), memory="8M", console=False)
    if where in ("pool", "supervisor"):
        assert made and shm.segments(made[0]) == []
    assert list(base.iterdir()) == []


def test_a_pool_larger_than_dev_shm_is_one_sentence_and_leaves_nothing(dataset, tmp_path):
    import sys
    from pathlib import Path

    st = os.statvfs("/dev/shm")
    too_much = st.f_bavail * st.f_frsize + (1 << 30)
    base = tmp_path / "runs"
    env = dict(os.environ, PCVR_RUN_BASE=str(base))
    p = subprocess.Popen(
        [str(Path(sys.executable).with_name("pcvr")), "run", dataset, "--quiet", "--memory", str(too_much)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=tmp_path,
    )
    out, err = p.communicate(timeout=60)
    err = err.strip()
    assert p.returncode == 2, (p.returncode, out, err)
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    assert err.startswith("pcvr run: cannot create") and "--memory" in err and err.endswith("."), err
    assert shm.segments(f"pcvr_{p.pid}_") == []
    assert not base.exists() or list(base.iterdir()) == [], list(base.iterdir())


def test_ctrl_c_while_the_services_start_leaves_no_segment_and_no_run_file(dataset, tmp_path):
    import glob
    import signal
    import sys
    from pathlib import Path

    base = tmp_path / "runs"
    env = dict(os.environ, PCVR_RUN_BASE=str(base))
    p = subprocess.Popen(
        [
            str(Path(sys.executable).with_name("pcvr")),
            "run",
            dataset,
            "--quiet",
            "--memory",
            "8M",
            "--pipeline",
            "simple",
            "--scale",
            "0.05",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=tmp_path,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 30
        while not glob.glob(str(base / "*" / "run.json")) and time.monotonic() < deadline and p.poll() is None:
            time.sleep(0.001)
        p.send_signal(signal.SIGINT)  # as soon as the run file exists: the services are starting
        _, err = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    assert "Traceback" not in err, err
    assert shm.segments(f"pcvr_{p.pid}_") == []
    assert glob.glob(str(base / "*" / "run.json")) == []


def test_stats_past_with_no_frames_answers_at_once(launcher):
    t0 = time.monotonic()
    answer = _ask(launcher, "stats", {"frames": 90, "past": True}, rid="p", timeout=3.0)
    assert time.monotonic() - t0 < 1.0
    assert answer["status"] == "ok" and answer["body"]["frames"] == 0, answer
    assert launcher.waiting_stats == []


def test_a_running_pcvr_run_survives_malformed_service_messages(dataset, tmp_path):
    """End to end: the messages go to the launcher_in socket named in a live run's run file."""
    import signal
    import sys
    from pathlib import Path

    from protocol.addresses import find_runs
    from services.launcher.client import Client

    base = tmp_path / "runs"
    env = dict(os.environ, PCVR_RUN_BASE=str(base))
    p = subprocess.Popen(
        [
            str(Path(sys.executable).with_name("pcvr")),
            "run",
            dataset,
            "--quiet",
            "--memory",
            "8M",
            "--pipeline",
            "simple",
            "--scale",
            "0.05",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=env,
        cwd=tmp_path,
        start_new_session=True,
    )
    ctx = zmq.Context.instance()
    push = ctx.socket(zmq.PUSH)
    push.setsockopt(zmq.LINGER, 0)
    try:
        deadline = time.monotonic() + 60
        info = None
        while info is None and time.monotonic() < deadline and p.poll() is None:
            runs = [r for r in find_runs(base) if r.launcher_pid == p.pid]
            info = runs[0] if runs else None
            time.sleep(0.1)
        assert info is not None, "run did not start"
        c = Client(info, timeout=10)
        assert c.status().run_id == info.run_id
        push.connect(info.addresses["launcher_in"])
        send_envelope(push, make("heartbeat", {"service": "render", "state": "x"}))  # no pid
        send_envelope(push, make("heartbeat", {"service": "lod", "pid": "12"}))  # pid not an int
        send_envelope(push, make("eye_image", {"width": 1, "height": 1, "frame": 1, "rgba": [1, 2]}, id="cmd-nobody"))
        push.send_multipart([b"heartbeat", b"\x00not an envelope"])
        time.sleep(1.0)
        assert p.poll() is None, "the launcher died of a malformed message"
        assert c.status().run_id == info.run_id
    finally:
        push.close(0)
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
    assert p.returncode == 0
    assert shm.segments(f"pcvr_{p.pid}_") == []


def test_a_frame_stats_without_its_frame_is_skipped_and_stats_still_answer(launcher):
    L = launcher
    good = {
        "frame": 1,
        "cpu_ms": 1.0,
        "gpu_ms": 1.0,
        "wall_ms": 2.0,
        "drain_ms": 0.1,
        "upload_ms": 0.1,
        "draw_ms": 0.5,
        "submit_ms": 0.1,
        "points": 10,
        "nodes": 1,
        "uploads": 0,
    }
    deadline = time.monotonic() + 5
    while L.frame_log.seen == 0 and time.monotonic() < deadline:  # until the SUB is connected
        send_envelope(L._test_rpub, make("frame_stats", dict(good, frame=0)))
        _pump_for(L, 0.05)
    base = L.frame_log.seen
    send_envelope(
        L._test_rpub, make("frame_stats", {k: v for k, v in good.items() if k != "frame"})
    )  # would KeyError in summarize
    send_envelope(L._test_rpub, make("frame_stats", dict(good, cpu_ms="fast")))
    send_envelope(L._test_rpub, make("pose", {"frame": "x"}))
    send_envelope(L._test_rpub, make("frame_stats", good))
    send_envelope(L._test_rpub, make("frame_stats", dict(good, frame=2)))
    _pump_for(L, 0.5)
    assert L.frame_log.seen == base + 2 and L.frame_log.last_pose is None
    answer = _ask(L, "stats", {"frames": 2, "past": True}, rid="f")
    assert answer["status"] == "ok" and answer["body"]["frames"] == 2, answer
    assert _ask(L, "status", rid="g")["status"] == "ok"
