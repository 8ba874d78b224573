"""protocol.dataset: a built dataset opens, reads nodes by column, and every way a dataset can be
broken is one DatasetError sentence, never a traceback or a wrong node."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from protocol.dataset import DatasetError, DatasetMeta, open_dataset

DATA = Path(__file__).resolve().parents[2] / "data"


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    from services.loader.build import build_dataset

    out = tmp_path_factory.mktemp("ds") / "a.pcvr"
    build_dataset([str(DATA / "autzen_trim.laz")], str(out), leaf_size=10_000)
    return out


def copy(built, tmp_path) -> Path:
    dst = tmp_path / "c.pcvr"
    shutil.copytree(built, dst)
    return dst


def test_reads_only_the_columns_asked_and_world_coordinates(built):
    with open_dataset(built) as ds:
        b = ds.read_node(0, ["classification"])
        assert b.schema.names == ["classification"] and b.num_rows == ds.nodes.own_count[0]
        w = ds.node_xyz_world(0)
        q = ds.node_xyz_int(0)
        np.testing.assert_allclose(w, q * ds.scale + ds.offset, rtol=0, atol=0)
        assert (w >= ds.nodes.bbox_min[0] - 1e-9).all() and (w <= ds.nodes.bbox_max[0] + 1e-9).all()


def test_bad_node_ids_and_columns_are_refused(built):
    with open_dataset(built) as ds:
        for bad in (-1, len(ds.nodes)):
            with pytest.raises(DatasetError, match="no node"):
                ds.read_node(bad)
        with pytest.raises(DatasetError, match="no attribute 'colour'"):
            ds.read_node(0, ["colour"])


def test_newer_minor_fields_are_tolerated_and_a_new_major_refused(built, tmp_path):
    d = copy(built, tmp_path)
    meta = json.loads((d / "meta.json").read_text())
    meta["format_version"] = "1.7"
    meta["something_new"] = {"x": 1}
    (d / "meta.json").write_text(json.dumps(meta))
    with open_dataset(d) as ds:
        assert ds.meta.point_count == 110_000
    meta["format_version"] = "2.0"
    (d / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(DatasetError, match="format version 2.0"):
        open_dataset(d)


@pytest.mark.parametrize(
    "breakage,needle",
    [
        ("no_dir", "not a pcvr dataset directory"),
        ("no_meta", "no meta.json"),
        ("bad_json", "not valid JSON"),
        ("not_object", "JSON object"),
        ("other_format", "not a pcvr dataset"),
        ("missing_field", "lacks the field"),
        ("no_point_files", "lists no point files"),
        ("no_readable_point_file", "none of its point files reads"),
        ("count_mismatch", "hierarchy has"),
        ("bad_hierarchy", "hierarchy.arrow does not read as an Arrow file"),
    ],
)
def test_broken_datasets_give_one_sentence(built, tmp_path, breakage, needle):
    d = copy(built, tmp_path)
    meta = json.loads((d / "meta.json").read_text())
    if breakage == "no_dir":
        d = tmp_path / "nothing"
    elif breakage == "no_meta":
        (d / "meta.json").unlink()
    elif breakage == "bad_json":
        (d / "meta.json").write_text("{ not json")
    elif breakage == "not_object":
        (d / "meta.json").write_text("[1, 2]")
    elif breakage == "other_format":
        meta["format"] = "potree"
    elif breakage == "missing_field":
        del meta["scale"]
    elif breakage == "no_point_files":
        meta["point_files"] = []
    elif breakage == "no_readable_point_file":
        meta["point_files"] = ["points/gone.arrow"]
    elif breakage == "count_mismatch":
        meta["node_count"] += 1
    elif breakage == "bad_hierarchy":
        (d / "hierarchy.arrow").write_bytes(b"garbage")
    if breakage in ("other_format", "missing_field", "no_point_files", "no_readable_point_file", "count_mismatch"):
        (d / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(DatasetError) as err:
        open_dataset(d)
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_meta_round_trips_through_json(built):
    with open_dataset(built) as ds:
        again = DatasetMeta.from_json(ds.meta.to_json())
        assert again == ds.meta


def _bucket(d: Path) -> Path:
    """The point file of the subtree buckets (the top file holds the root)."""
    return next(p for p in sorted((d / "points").iterdir()) if p.name != "top.arrow")


def test_a_truncated_or_missing_point_file_costs_only_its_nodes(built, tmp_path):
    d = copy(built, tmp_path)
    bucket = _bucket(d)
    bucket.write_bytes(bucket.read_bytes()[: bucket.stat().st_size // 2])
    with open_dataset(d) as ds:
        lost = ds.damaged_nodes()
        assert list(ds.damaged.values()) == [
            f"{bucket} is not a whole Arrow file ({bucket.stat().st_size} bytes; truncated?)."
        ]
        assert len(lost) and 0 not in lost
        assert ds.read_node(0).num_rows == ds.nodes.own_count[0]  # the top file serves
        with pytest.raises(DatasetError, match=f"node {lost[0]} is unreadable: {bucket}"):
            ds.read_node(int(lost[0]))
    meta = json.loads((d / "meta.json").read_text())
    meta["point_files"] = [p if p == "points/top.arrow" else "points/gone.arrow" for p in meta["point_files"]]
    (d / "meta.json").write_text(json.dumps(meta))
    with open_dataset(d) as ds:
        assert "gone.arrow does not read" in next(iter(ds.damaged.values()))


TRUNCATE_WHILE_OPEN = """
import sys
from pathlib import Path
from protocol.dataset import DatasetError, open_dataset
d = Path(sys.argv[1])
bucket = next(p for p in sorted((d / "points").iterdir()) if p.name != "top.arrow")
with open_dataset(d) as ds:
    nodes = [int(n) for n in range(len(ds.nodes)) if ds.nodes.file[n] == ds.nodes.file[len(ds.nodes) - 1]]
    with open(bucket, "r+b") as f:
        f.truncate(bucket.stat().st_size // 2)
    read = refused = 0
    for n in nodes:
        try:
            ds.read_node(n).column("X").to_numpy().sum()
            read += 1
        except DatasetError as exc:
            assert str(bucket) in str(exc) and f"node {n}" in str(exc), exc
            refused += 1
    print(read, refused)
"""


def test_a_file_truncated_while_open_is_an_error_not_a_sigbus(built, tmp_path):
    import subprocess
    import sys

    d = copy(built, tmp_path)
    out = subprocess.run(
        [sys.executable, "-c", TRUNCATE_WHILE_OPEN, str(d)],
        capture_output=True,
        text=True,
        cwd=Path(__file__).resolve().parents[2],
        timeout=60,
    )
    assert out.returncode == 0, out.stderr  # -7 (SIGBUS) before the byte ranges were checked
    read, refused = map(int, out.stdout.split())
    assert read > 0 and refused > 0  # the half that is left still serves


def test_a_corrupted_record_batch_is_an_error_naming_the_node(built, tmp_path):
    d = copy(built, tmp_path)
    bucket = _bucket(d)
    with open_dataset(d) as ds:
        n = len(ds.nodes) - 1
        start, end = (int(v) for v in ds._files[int(ds.nodes.file[n])].blocks[int(ds.nodes.batch[n])])
    data = bytearray(bucket.read_bytes())
    data[start : start + 16] = b"\x00" * 16  # the message header of that batch
    bucket.write_bytes(bytes(data))
    with open_dataset(d) as ds:
        with pytest.raises(DatasetError, match=f"{bucket}: node {n} does not read"):
            ds.read_node(n)
        assert ds.read_node(0).num_rows > 0


# meta.json values the fuzzer (bench/fuzz.py) wrote, each a TypeError or ValueError in a reader
# before its field was checked: now one sentence naming meta.json, the field and what it must be.
@pytest.mark.parametrize(
    "key, value, must",
    [
        ("point_count", {"a": None}, "a whole number >= 0"),
        ("offset", [], "three finite numbers"),
        ("scale", ["1", 0.01, 0.01], "three positive finite numbers"),
        ("bbox_min", ["", 0, 0], "three finite numbers"),
        ("attributes", "intensity", "a list of"),
        ("point_files", [False], "a list of file names inside the dataset"),
        ("point_files", ["../../etc/passwd"], "a list of file names inside the dataset"),
        ("crs_wkt", {"x": 1}, "a string or null"),
        ("build", None, "an object"),
        ("rgb_bits", 12, "8 or 16"),
    ],
)
def test_a_meta_field_of_the_wrong_type_is_one_sentence(built, tmp_path, key, value, must):
    d = copy(built, tmp_path)
    meta = json.loads((d / "meta.json").read_text())
    meta[key] = value
    (d / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(DatasetError) as e:
        open_dataset(d)
    assert str(d / "meta.json") in str(e.value) and f"the field {key!r} must be {must}" in str(e.value)


def test_a_meta_json_that_is_not_utf8_is_one_sentence(built, tmp_path):
    d = copy(built, tmp_path)
    data = bytearray((d / "meta.json").read_bytes())
    data[20:21] = b"\xea"
    (d / "meta.json").write_bytes(bytes(data))
    with pytest.raises(DatasetError, match=r"meta\.json is not UTF-8 text \(byte 20\)"):
        open_dataset(d)


def _rewrite_hierarchy(d: Path, change) -> None:
    import pyarrow as pa

    with pa.OSFile(str(d / "hierarchy.arrow")) as f:
        table = change(pa.ipc.open_file(f).read_all())
    with pa.OSFile(str(d / "hierarchy.arrow"), "wb") as sink, pa.ipc.new_file(sink, table.schema) as w:
        w.write_table(table)


@pytest.mark.parametrize(
    "change, why",
    [
        (lambda t: t.slice(0, 0), "has no nodes"),  # was a ValueError from max() of no nodes
        (lambda t: t.slice(1), "its rows are not in node-id order"),  # did not name the file
    ],
)
def test_a_damaged_hierarchy_names_its_file(built, tmp_path, change, why):
    d = copy(built, tmp_path)
    _rewrite_hierarchy(d, change)
    with pytest.raises(DatasetError) as e:
        open_dataset(d)
    assert str(d / "hierarchy.arrow") in str(e.value) and why in str(e.value)


def test_a_file_truncated_between_a_nodes_metadata_and_its_columns_is_an_error(built, tmp_path):
    """The window a size check before a mapped copy left open (issue 11): the bytes are read with
    pread and their count checked, so a truncation at any moment is one sentence."""
    from protocol.storage import LocalSource

    d = copy(built, tmp_path)
    with open_dataset(d) as ds:
        n = len(ds.nodes) - 1
        f = ds._files[int(ds.nodes.file[n])]
        real = LocalSource.read_into

        def truncate_then_read(self, offset, view):
            os.truncate(self.path, offset)  # after the metadata came, before the columns do
            return real(self, offset, view)

        f.source.read_into = truncate_then_read.__get__(f.source)
        with pytest.raises(DatasetError, match=f"{f.name} was truncated: node {n} lay at bytes"):
            ds.read_node(n, ("X", "Y", "Z"))
