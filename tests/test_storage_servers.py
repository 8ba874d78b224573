"""The loopback storage servers count what they serve and honour Range, as the tests rely on."""

from __future__ import annotations

import urllib.error
import urllib.request

import pytest

from tests.storage_servers import _moto_s3, http_server, s3_server  # noqa: F401


def _get(url: str, rng: str | None = None) -> tuple[int, bytes]:
    req = urllib.request.Request(url, headers={"Range": rng} if rng else {})
    with urllib.request.urlopen(req, timeout=5) as r:
        return r.status, r.read()


def test_http_server_serves_ranges_and_counts_bytes(http_server):
    (http_server.root / "a.bin").write_bytes(bytes(range(100)))
    assert _get(f"{http_server.url}/a.bin", "bytes=10-19") == (206, bytes(range(10, 20)))
    assert _get(f"{http_server.url}/a.bin", "bytes=-5") == (206, bytes(range(95, 100)))
    assert _get(f"{http_server.url}/a.bin")[1] == bytes(range(100))
    assert http_server.bytes_served == 10 + 5 + 100
    http_server.fault = lambda method, path: 403
    with pytest.raises(urllib.error.HTTPError) as err:
        _get(f"{http_server.url}/a.bin")
    assert err.value.code == 403


def test_moto_server_counts_object_bytes(s3_server, tmp_path):
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "x.bin").write_bytes(b"0123456789")
    url = s3_server.upload(tmp_path / "d", "set")
    assert url == f"s3://{s3_server.bucket}/set"
    body = s3_server.client().get_object(Bucket=s3_server.bucket, Key="set/x.bin", Range="bytes=2-4")["Body"].read()
    assert body == b"234"
    assert s3_server.bytes_served == 3
