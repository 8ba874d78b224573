"""receive: every waiting message, typed; malformed ones skipped with one warning line each."""

import logging
import time

import numpy as np
import zmq

from protocol import messages as M
from protocol.envelope import make
from services.runtime.transport import receive, send, send_envelope


def _pair():
    ctx = zmq.Context.instance()
    pull, push = ctx.socket(zmq.PULL), ctx.socket(zmq.PUSH)
    addr = f"inproc://transport-{time.monotonic_ns()}"
    pull.bind(addr)
    push.connect(addr)
    return pull, push


def _receive_all(pull, n_sent, log):
    got = []
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline and len(got) < n_sent:
        pull.poll(100)
        got += receive(pull, log)
    return got


def test_receive_yields_only_well_formed_messages_and_logs_each_skipped_one(caplog):
    pull, push = _pair()
    envs = [
        make("resident", {"frame": 1, "keys": b"\0" * 16}, sender="render"),
        make("resident", {"frame": 1, "keys": b"\0" * 9}, sender="render"),  # cut uint64
        make("load_request", {"seq": 1, "clouds": b""}, sender="lod"),  # no nodes
        make("input", {"source": "api", "kind": "key", "code": 7}, sender="x"),  # code not a str
        make("no_such_type", {}, sender="future"),  # unknown: silent
        make("rig_move", {"yaw": 1.0}, sender="i"),
    ]
    for env in envs:
        send_envelope(push, env)
    push.send_multipart([b"pose", b"\xc1 not msgpack"], copy=False)  # bad bytes
    with caplog.at_level(logging.WARNING):
        time.sleep(0.2)
        got = [m for _, m in receive(pull, logging.getLogger("test"))]
    assert [m.TYPE for m in got] == ["resident", "rig_move"] and len(got[0].keys) == 2
    skipped = [r.getMessage() for r in caplog.records]
    assert len(skipped) == 4 and "'resident'" in skipped[0] and "'load_request'" in skipped[1]
    assert "'input'" in skipped[2] and "msgpack" in skipped[3]
    pull.close(0), push.close(0)


def test_arrays_arrive_as_their_declared_dtype_and_width():
    pull, push = _pair()
    points = np.array([[637148.02, 849062.46, 422.24], [1e7, -1e7, 0.001]])
    send(push, M.Overlay(3, [0, 1], points, [[0, 1]], ["1.000 m"]), sender="interaction")
    ((env, msg),) = _receive_all(pull, 1, logging.getLogger("test"))
    assert msg.points.dtype == np.float64 and msg.points.shape == (2, 3) and np.array_equal(msg.points, points)
    assert msg.segments.shape == (1, 2) and msg.clouds.dtype == np.int32 and not msg.points.flags.writeable
    assert env.sender == "interaction"
    pull.close(0), push.close(0)
