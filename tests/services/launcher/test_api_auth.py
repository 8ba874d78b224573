"""A run whose API is bound beyond 127.0.0.1 takes only requests signed with its key.

One real run bound to ``tcp://127.0.0.2`` (a loopback address, but not the one that counts as
local, so the rule applies) and real second clients connecting from other loopback addresses
(``tcp://SOURCE:0;127.0.0.2:PORT``): one with a wrong key, one with none, one replaying a signed
request it recorded. Each is refused with one sentence, changes nothing, and the run goes on.
"""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path

import pytest
import zmq

from protocol import api as A
from protocol import auth, codec
from protocol.addresses import _free_tcp_port
from protocol.envelope import to_json
from services.launcher.client import ApiError, Client
from tests.live_run import build_autzen, start_run, stop_run, until

HOST = "127.0.0.2"


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    dataset = build_autzen(tmp_path_factory)
    base = tmp_path_factory.mktemp("runs")
    endpoint = f"tcp://{HOST}:{_free_tcp_port(HOST)}"
    proc, info, client, env = start_run(dataset, base, "--api", endpoint)
    yield {"proc": proc, "info": info, "client": client, "endpoint": endpoint, "port": endpoint.rsplit(":", 1)[1]}
    client.close()
    stop_run(proc, info)


def _from(run, source: str, **kw) -> Client:
    """A client whose connection comes from ``source`` (another loopback address)."""
    return Client(endpoint=f"tcp://{source}:0;{HOST}:{run['port']}", timeout=10, **kw)


def _log(run) -> str:
    return (Path(run["info"].run_dir) / "pcvr.log").read_text()


def test_the_key_is_private_and_named_by_the_run_file(run):
    info = run["info"]
    assert info.key_file == str(Path(info.run_dir) / auth.KEY_FILE)
    assert stat.S_IMODE(os.stat(info.key_file).st_mode) == 0o600
    assert stat.S_IMODE(os.stat(info.run_dir).st_mode) == 0o700
    assert run["client"].key is not None  # found through the run file
    assert run["client"].status().run_id == info.run_id


def test_no_key_and_a_wrong_key_are_refused_and_change_nothing(run, tmp_path):
    good = run["client"]
    before = good.config_get("edl.strength").value
    with _from(run, "127.0.0.3") as none:
        for _ in range(3):
            with pytest.raises(ApiError, match="request refused: it is not signed"):
                none.config_set("edl.strength", before + 1)
        with pytest.raises(ApiError, match="request refused"):
            none.status()
        with pytest.raises(ApiError, match="request refused"):
            none.shutdown()
    wrong = tmp_path / "wrong.key"
    auth.new_key_file(wrong)
    with _from(run, "127.0.0.4", key_file=wrong) as bad:
        with pytest.raises(ApiError, match="request refused: its signature does not match"):
            bad.config_set("edl.strength", before + 2)
    assert good.config_get("edl.strength").value == before
    log = _log(run)
    assert log.count("refused an API request from 127.0.0.3") == 1  # once per peer, however many
    assert log.count("refused an API request from 127.0.0.4") == 1
    assert all(s["alive"] for s in good.status().services.values())


def test_a_replayed_request_is_refused(run):
    key = auth.read_key_file(run["info"].key_file)
    payload = to_json(codec.envelope(A.ConfigSet({"edl.strength": 3.5}), sender="client", id="r1"))
    frames = auth.sign(key, payload)
    ctx = zmq.Context.instance()
    sock = ctx.socket(zmq.DEALER)
    sock.setsockopt(zmq.LINGER, 0)
    sock.connect(f"tcp://127.0.0.5:0;{HOST}:{run['port']}")
    try:
        sock.send_multipart(frames)
        assert sock.poll(10000)
        first = auth.split(sock.recv_multipart())
        assert first[1] is not None and auth.signature_matches(key, first[1], first[2])  # a signed reply
        assert json.loads(first[2])["status"] == "ok"
        run["client"].config_set("edl.strength", 1.25)
        sock.send_multipart(frames)  # the same bytes again
        assert sock.poll(10000)
        second = json.loads(auth.split(sock.recv_multipart())[2])
        assert second["status"] == "error" and "replays a message" in second["error"]
    finally:
        sock.close(0)
    assert run["client"].config_get("edl.strength").value == 1.25


def test_a_remote_request_names_no_server_side_file(run, tmp_path):
    head = tmp_path / "secret_path.csv"
    head.write_text("0,0,0,50,0,-20\n2,10,0,50,0,-20\n")
    c = run["client"]
    raw = c.raw(to_json(codec.envelope(A.PathPlay(str(head)), sender="client", id="p1")))
    assert raw["status"] == "error" and "opens no file a request names" in raw["error"]
    played = c.path_play(head)  # the client reads the file and sends its poses
    assert played.path == "secret_path.csv" and played.duration_s == pytest.approx(2.0)
    assert c.path_play("orbit").path == "orbit"


def test_the_run_is_unharmed(run):
    c = run["client"]
    until(lambda: c.stats(frames=3).frames == 3, 30, "frames after the refusals")
    st = c.status()
    assert all(s["alive"] and s["restarts"] == 0 for s in st.services.values())
    assert run["proc"].poll() is None
