"""protocol.storage through protocol.dataset: a dataset on a loopback HTTP server or S3 (moto)
opens from its URL and a node read fetches only its record batch's metadata and the buffers of
the columns asked for; a second open is served by the block cache; faults are one sentence
naming the URL and never showing a secret."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from protocol.block_cache import BlockCache
from protocol.dataset import COORDINATE_COLUMNS, DatasetError, StorageError, open_dataset
from protocol.storage import coalesce
from tests.storage_servers import _moto_s3, free_port, http_server, s3_server, small_dataset  # noqa: F401

DATA = Path(__file__).resolve().parents[2] / "data"
SECRET = "pcvr-test-secret-9f8e7d6c5b4a"


@pytest.fixture
def built(small_dataset):
    return small_dataset


def _points_bytes(server) -> int:
    return sum(n for path, n in server.counter.bytes_by_path.items() if "/points/" in path)


def _expected_bytes(local, node: int, columns) -> int:
    """The batch's metadata plus the data buffers of ``columns`` (no nulls: no validity bytes),
    adjacent ones fetched as one range with Arrow's padding between them (``coalesce``: an odd
    point count pads each int32 column by 4 bytes)."""
    fi, bi = int(local.nodes.file[node]), int(local.nodes.batch[node])
    f = local._files[fi]
    _, layout = f._batch_meta(bi)
    ranges = [tuple(int(v) for v in layout.buffers[f._layout[c][1]]) for c in columns]
    assert sum(n for _, n in ranges) == sum(local.read_node(node).column(c).nbytes for c in columns)
    return int(f.meta_len[bi]) + sum(n for _, n in coalesce(ranges))


@pytest.mark.parametrize("kind", ["http", "s3"])
def test_a_node_read_fetches_only_its_columns_and_a_second_open_is_cached(kind, built, tmp_path, request, monkeypatch):
    server = request.getfixturevalue("http_server" if kind == "http" else "s3_server")
    url = server.upload(built, "a.pcvr")
    cache = BlockCache(tmp_path / "cache", 1 << 30)
    local = open_dataset(built)
    node = len(local.nodes) - 1
    columns = COORDINATE_COLUMNS + ("intensity",)
    with open_dataset(url, cache) as ds:
        assert ds.remote and len(ds.nodes) == len(local.nodes)
        opened = _points_bytes(server)
        total = sum((built / f).stat().st_size for f in local.meta.point_files)
        assert opened < total / 4  # footers and schemas, not the files
        server.reset()
        batch = ds.read_node(node, columns)
        assert batch.equals(local.read_node(node, columns))
        assert _points_bytes(server) == _expected_bytes(local, node, columns)
        whole = int(np.diff(local._files[int(local.nodes.file[node])].blocks[int(local.nodes.batch[node])])[0])
        assert _points_bytes(server) < whole  # only the columns asked for, not the record batch
        server.reset()  # another scheme (or a pick): only the columns not fetched yet cross the wire
        assert ds.read_node(node, COORDINATE_COLUMNS).equals(local.read_node(node, COORDINATE_COLUMNS))
        assert ds.read_node(node, ("X", "red")).equals(local.read_node(node, ("X", "red")))
        assert _points_bytes(server) == local.read_node(node).column("red").nbytes
    server.reset()
    with open_dataset(url, cache) as ds:
        assert ds.read_node(node, columns).equals(batch)
        assert _points_bytes(server) == 0  # footers, schemas and the node from the cache
        assert ds.transfer_stats["cache_hits"] > 0
        assert [p for _, p, _ in server.served] == [p for _, p, _ in server.served if p.endswith("meta.json")]
    local.close()


def test_a_dataset_rebuilt_under_its_url_does_not_read_the_old_blocks(built, tmp_path, http_server):
    url = http_server.upload(built, "a.pcvr")
    cache = BlockCache(tmp_path / "cache", 1 << 30)
    with open_dataset(url, cache) as ds:
        ds.read_node(0)
    meta = http_server.root / "a.pcvr" / "meta.json"
    raw = json.loads(meta.read_text())
    raw["build"]["rebuilt"] = True
    meta.write_text(json.dumps(raw))
    http_server.reset()
    with open_dataset(url, cache) as ds:
        ds.read_node(0)
    assert _points_bytes(http_server) > 0


def test_a_remote_dataset_without_meta_json_is_not_complete(built, http_server):
    url = http_server.upload(built, "a.pcvr")
    (http_server.root / "a.pcvr" / "meta.json").unlink()
    with pytest.raises(DatasetError, match=f"{url} has no meta.json: it is not a complete pcvr dataset"):
        open_dataset(url, BlockCache(http_server.root / "c", 0))


def test_http_faults_are_one_sentence_naming_the_url(built, http_server, tmp_path):
    url = http_server.upload(built, "a.pcvr")
    cache = BlockCache(tmp_path / "cache", 0)
    http_server.fault = lambda method, path: 403
    with pytest.raises(StorageError, match=f"{url}/meta.json: access denied \\(HTTP 403\\)") as err:
        open_dataset(url, cache)
    assert err.value.kind == "denied"
    http_server.fault = None
    refused = f"http://127.0.0.1:{free_port()}/a.pcvr"
    with pytest.raises(StorageError, match=f"{refused}/meta.json: the connection was refused") as err:
        open_dataset(refused, cache)
    assert err.value.kind == "unreachable"
    with open_dataset(url, cache) as ds:  # a points file gone: its nodes are damaged, the rest serves
        (http_server.root / "a.pcvr" / ds.meta.point_files[1]).unlink()
    with open_dataset(url, cache) as ds:
        assert list(ds.damaged.values()) == [
            f"{url}/{ds.meta.point_files[1]} does not read (does not exist (HTTP 404))."
        ]
        assert ds.read_node(0).num_rows == ds.nodes.own_count[0]


def test_a_server_that_ignores_range_is_refused_not_downloaded(built, http_server, tmp_path):
    from protocol.storage import HTTPSource, HTTPStore

    url = http_server.upload(built, "a.pcvr")
    store = HTTPStore(url)
    real = store.request
    store.request = lambda rel, rng: real(rel, None)  # what a server without Range support answers
    with pytest.raises(StorageError, match="does not honour byte ranges"):
        HTTPSource(store, "points/top.arrow").read(0, 100)


def test_s3_faults_and_credentials_never_show_a_secret(built, s3_server, tmp_path, monkeypatch):
    import s3fs

    monkeypatch.setenv("AWS_SECRET_ACCESS_KEY", SECRET)
    s3fs.S3FileSystem.clear_instance_cache()
    url = s3_server.upload(built, "a.pcvr")
    cache = BlockCache(tmp_path / "cache", 0)
    with open_dataset(url, cache) as ds:  # moto takes any key: AWS_ENDPOINT_URL alone reached it
        assert ds.read_node(0).num_rows > 0
    with open_dataset(url, cache) as ds:  # an object cut short under a reader: truncated, not retried
        n = len(ds.nodes) - 1
        key = f"a.pcvr/{ds.meta.point_files[int(ds.nodes.file[n])]}"
        s3_server.client().put_object(Bucket=s3_server.bucket, Key=key, Body=b"ARROW1")
        with pytest.raises(DatasetError, match=f"{key} was truncated: node {n}") as err:
            ds.read_node(n, COORDINATE_COLUMNS)
        assert not isinstance(err.value, StorageError)
    with pytest.raises(DatasetError) as err:
        open_dataset(f"s3://{s3_server.bucket}/nothing.pcvr", cache)
    assert f"s3://{s3_server.bucket}/nothing.pcvr has no meta.json" in str(err.value)
    monkeypatch.setenv("AWS_ENDPOINT_URL", f"http://127.0.0.1:{free_port()}")
    s3fs.S3FileSystem.clear_instance_cache()  # a process reads its environment once
    with pytest.raises(StorageError) as err:
        open_dataset(url.replace("a.pcvr", "b.pcvr"), cache)
    assert err.value.kind == "unreachable" and "b.pcvr/meta.json" in str(err.value)
    assert SECRET not in str(err.value) and "\n" not in str(err.value)
    s3fs.S3FileSystem.clear_instance_cache()


def test_user_info_in_an_http_url_is_basic_auth_and_never_shown(built, http_server):
    import base64

    url = http_server.upload(built, "a.pcvr").replace("http://", f"http://reader:{SECRET}@")
    http_server.fault = lambda method, path: 403
    with pytest.raises(StorageError) as err:
        open_dataset(url, BlockCache(http_server.root / "c", 0))
    assert SECRET not in str(err.value) and "http://127.0.0.1" in str(err.value)
    sent = http_server.counter.headers[0]["Authorization"]
    assert base64.b64decode(sent.removeprefix("Basic ")).decode() == f"reader:{SECRET}"


def test_urls_in_messages_lose_user_info_and_query():
    from protocol.storage import display_url

    assert display_url(f"https://me:{SECRET}@host:8443/x.pcvr?X-Amz-Signature={SECRET}") == "https://host:8443/x.pcvr"
