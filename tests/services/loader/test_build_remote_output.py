"""`pcvr build -o s3://...` against moto's S3 server on loopback: the objects are the local
build's files byte for byte, and a build that fails after writing node objects removes them all."""

from __future__ import annotations

import pytest

from services.loader.build import build_dataset
from services.loader.build.progress import Progress
from tests.storage_servers import _moto_s3, s3_server  # noqa: F401

from .test_build_dask import tiles, tree_digest  # noqa: F401 (tiles: a fixture)

BUILD = dict(leaf_size=500, memory_limit="64M", workers=4)


def keys(server, prefix):
    got = server.client().list_objects_v2(Bucket=server.bucket, Prefix=prefix + "/")
    return sorted(o["Key"] for o in got.get("Contents", []))


def download(server, prefix, into):
    for key in keys(server, prefix):
        target = into / key[len(prefix) + 1 :]
        target.parent.mkdir(parents=True, exist_ok=True)
        server.client().download_file(server.bucket, key, str(target))
    return into


def test_a_build_to_s3_writes_the_local_build_byte_for_byte(tiles, s3_server, tmp_path):
    local = tmp_path / "local.pcvr"
    build_dataset(tiles, str(local), **BUILD)
    rep = build_dataset(tiles, f"s3://{s3_server.bucket}/town.pcvr", **BUILD)
    assert rep.buckets >= 3
    got = download(s3_server, "town.pcvr", tmp_path / "got")
    assert tree_digest(got) == tree_digest(local)
    with pytest.raises(Exception, match="already exists"):
        build_dataset(tiles, f"s3://{s3_server.bucket}/town.pcvr", **BUILD)


class StopWhileBuilding(Progress):
    """Interrupts the build at its first finished bucket (node objects are written by then)."""

    def __init__(self, server, prefix):
        super().__init__(enabled=False)
        self.server, self.prefix, self.seen = server, prefix, []

    def advance(self, n):
        if self._phase == "building":
            self.seen = keys(self.server, self.prefix)
            raise KeyboardInterrupt


def test_a_failed_build_to_s3_removes_every_object_it_wrote(tiles, s3_server):
    stop = StopWhileBuilding(s3_server, "broken.pcvr")
    with pytest.raises(KeyboardInterrupt):
        build_dataset(tiles, f"s3://{s3_server.bucket}/broken.pcvr", progress=stop, **BUILD)
    assert any(k.endswith(".arrow") for k in stop.seen), "the build had not written a node object yet"
    assert not any(k.endswith("meta.json") for k in stop.seen), "meta.json must come last"
    assert keys(s3_server, "broken.pcvr") == []
