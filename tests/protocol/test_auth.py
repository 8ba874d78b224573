"""Signed API envelopes: the signature, the time window, the nonces, the key file's mode, and
which endpoints need a key."""

from __future__ import annotations

import json
import os

import pytest

from protocol import auth

KEY = b"0123456789abcdef0123456789abcdef"
PAYLOAD = b'{"type": "shutdown", "id": "1"}'


@pytest.mark.parametrize(
    "endpoint, needed",
    [
        ("ipc:///tmp/pcvr/api.sock", False),
        ("tcp://127.0.0.1:5555", False),
        ("tcp://localhost:5555", False),
        ("tcp://[::1]:5555", False),
        ("tcp://0.0.0.0:5599", True),
        ("tcp://*:5599", True),
        ("tcp://127.0.0.2:5599", True),
        ("tcp://eth0:5599", True),
        ("tcp://example.org:5599", True),
        ("ws://127.0.0.1:5599", True),
    ],
)
def test_only_ipc_and_the_loopback_host_go_without_a_key(endpoint, needed):
    assert auth.requires_auth(endpoint) is needed


def test_a_signed_message_is_accepted_once():
    v = auth.Verifier(KEY)
    frames = [b"identity", *auth.sign(KEY, PAYLOAD)]
    prefix, signed, payload = auth.split(frames)
    assert prefix == [b"identity"] and payload == PAYLOAD
    assert v.check(signed, payload) is None
    assert "replays" in v.check(signed, payload)


def test_wrong_key_no_signature_and_a_changed_payload_are_refused():
    v = auth.Verifier(KEY)
    _, signed, payload = auth.split(auth.sign(b"another key, just as long as ours", PAYLOAD))
    assert "does not match" in v.check(signed, payload)
    prefix, unsigned, payload = auth.split([b"identity", PAYLOAD])
    assert unsigned is None and prefix == [b"identity"]
    assert "not signed" in v.check(unsigned, payload)
    _, signed, _ = auth.split(auth.sign(KEY, PAYLOAD))
    assert "does not match" in v.check(signed, PAYLOAD.replace(b"1", b"2"))


def test_bytes_cannot_move_between_header_and_payload():
    _, signed, payload = auth.split(auth.sign(KEY, PAYLOAD))
    moved = auth.Signed(signed.signature, signed.header[:-1])
    assert not auth.signature_matches(KEY, moved, signed.header[-1:] + payload)


def test_a_message_signed_outside_the_window_is_refused():
    v = auth.Verifier(KEY, window_s=60)
    _, old, payload = auth.split(auth.sign(KEY, PAYLOAD, now=1000.0))
    assert "window" in v.check(old, payload, now=1061.0)
    _, fresh, payload = auth.split(auth.sign(KEY, PAYLOAD, now=1000.0))
    assert v.check(fresh, payload, now=1030.0) is None


def test_nonces_are_forgotten_once_their_window_has_passed():
    v = auth.Verifier(KEY, window_s=10)
    for t in range(100):
        _, s, p = auth.split(auth.sign(KEY, PAYLOAD, now=float(t)))
        assert v.check(s, p, now=float(t)) is None
    assert len(v._seen) <= 11


def test_a_header_that_is_not_nonce_and_time_is_refused():
    header = json.dumps({"nonce": "x"}).encode()
    signed = auth.Signed(auth.signature(KEY, header, PAYLOAD), header)
    assert "nonce, time" in auth.Verifier(KEY).check(signed, PAYLOAD)


def test_key_files_are_private_and_refused_otherwise(tmp_path):
    path = tmp_path / "api.key"
    key = auth.new_key_file(path)
    assert os.stat(path).st_mode & 0o777 == 0o600
    assert auth.read_key_file(path) == key and len(key) == 64
    with pytest.raises(FileExistsError):
        auth.new_key_file(path)
    os.chmod(path, 0o644)
    with pytest.raises(auth.AuthError, match="other users.*chmod 600"):
        auth.read_key_file(path)
    short = tmp_path / "short.key"
    short.write_bytes(b"abc")
    os.chmod(short, 0o600)
    with pytest.raises(auth.AuthError, match="fewer"):
        auth.read_key_file(short)
    with pytest.raises(auth.AuthError, match="cannot read"):
        auth.read_key_file(tmp_path / "missing.key")
