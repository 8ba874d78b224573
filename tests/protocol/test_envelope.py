"""The envelope: round trips, tolerance to the unknown, refusal of another major version."""

import numpy as np
import pytest

from protocol import api as A
from protocol import codec
from protocol import messages as M
from protocol.envelope import PROTOCOL_VERSION, Envelope, ProtocolError, from_json, make, pack, to_json, unpack


def test_msgpack_round_trip_with_arrays():
    nodes = np.arange(1000, dtype=np.int32)
    msg = M.DrawList(
        7, 1.5, np.zeros(1000, np.int32).tobytes(), nodes.tobytes(), np.ones(1000, np.float32).tobytes(), "rgb", 10, 20
    )
    env = unpack(pack(codec.envelope(msg, sender="lod", id="x")))
    assert env.type == "draw_list" and env.sender == "lod" and env.id == "x" and env.v == PROTOCOL_VERSION
    back = codec.decode(env)
    assert back == msg
    assert np.array_equal(back.nodes, nodes)


def test_json_round_trip_writes_nan_as_null():
    env = make("config_get_reply", {"values": {"elevation.min": float("nan"), "budget": 3}}, status="ok")
    back = from_json(to_json(env))
    assert back.body["values"] == {"elevation.min": None, "budget": 3}
    assert back.ok


def test_unknown_type_and_extra_fields_are_ignored():
    assert codec.decode(Envelope(type="from_the_future", body={"x": 1})) is None
    hb = codec.decode(Envelope(type="heartbeat", body={"service": "lod", "pid": 3, "new_field": [1, 2]}))
    assert hb == M.Heartbeat("lod", 3)  # missing fields with defaults are filled


def test_missing_required_field_is_an_error():
    with pytest.raises(ProtocolError, match="lacks its field 'pid'"):
        codec.decode(Envelope(type="heartbeat", body={"service": "lod"}))


def test_newer_minor_accepted_other_major_refused():
    assert unpack(pack(Envelope(type="stop", v="1.99"))).v == "1.99"
    with pytest.raises(ProtocolError, match="speaks pcvr protocol 2.0, this process speaks 1"):
        from_json(b'{"type": "status", "v": "2.0"}')


@pytest.mark.parametrize(
    "payload",
    [b"", b"not json", b"[1, 2]", b'{"type": 5}', b'{"body": {}}', b'{"type": "status", "body": 3}', b"\xff\xfe"],
)
def test_malformed_json_raises_protocol_error(payload):
    with pytest.raises(ProtocolError):
        from_json(payload)


def test_malformed_msgpack_raises_protocol_error():
    with pytest.raises(ProtocolError):
        unpack(b"\xc1garbage")


def test_reply_carries_id_and_status_and_an_error_decodes_to_failed():
    req = make("shutdown", id="r1")
    ok, err = codec.reply(req, A.ShutdownReply(True), sender="x"), codec.reply(req, sender="x", error="nope")
    assert (ok.type, ok.id, ok.status, ok.body) == ("shutdown_reply", "r1", "ok", {"stopping": True})
    assert (err.type, err.status, err.error, err.ok, err.body) == ("shutdown_reply", "error", "nope", False, {})
    assert codec.decode(err) == codec.Failed("shutdown_reply", "nope")
    assert codec.decode(unpack(pack(ok))) == A.ShutdownReply(True)


def test_a_request_check_refuses_it_at_the_sender_and_on_decode():
    with pytest.raises(ProtocolError, match="between 1 and 20000"):
        A.StatsRequest(0)
    with pytest.raises(ProtocolError, match="between 1 and 20000"):
        codec.decode(make("stats", {"frames": -3}))


def test_node_keys_round_trip():
    c, n = np.array([0, 3, 65535], np.int32), np.array([0, 7, 2**31 - 1], np.int32)
    c2, n2 = M.split_keys(M.node_keys(c, n))
    assert np.array_equal(c, c2) and np.array_equal(n, n2)


def test_decode_knows_every_type_without_its_module_imported_first():
    import subprocess
    import sys

    code = (
        "from protocol import codec\n"
        "from protocol.envelope import make\n"
        "print(type(codec.decode(make('stop', {}))).__name__, type(codec.decode(make('measure_list'))).__name__)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["Stop", "MeasureList"]
