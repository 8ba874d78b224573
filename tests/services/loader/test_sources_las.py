"""LAS header fields at and past their limits: scales, offsets and point counts."""

from __future__ import annotations

import os
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from protocol.dataset import open_dataset
from services.loader.build import build_dataset
from services.loader.sources import SourceError, open_source

from .float_fixtures import read_all
from .las_fixtures import terrain_xyz, write_las

PCVR = str(Path(sys.executable).with_name("pcvr"))
SCALE_AT, OFFSET_AT, LEGACY_COUNT_AT, COUNT_AT = 131, 155, 107, 247  # byte offsets in the LAS header


def _patch(path: Path, at: int, fmt: str, value) -> Path:
    data = bytearray(path.read_bytes())
    struct.pack_into(fmt, data, at, value)
    path.write_bytes(bytes(data))
    return path


def _declare_count(path: Path, count: int) -> Path:
    _patch(path, LEGACY_COUNT_AT, "<I", count)
    if path.read_bytes()[25] >= 4:  # LAS 1.4 keeps a 64-bit count as well
        _patch(path, COUNT_AT, "<Q", count)
    return path


def _build_cli(path: Path, out: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [PCVR, "build", str(path), "-o", str(out), "--quiet"],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[3])},
    )


@pytest.mark.parametrize(
    "axis,field,value,pattern",
    [
        (0, "scale", -0.01, r"X scale is -0\.01; it must be a positive number\."),
        (1, "scale", 0.0, r"Y scale is 0; it must be a positive number\."),
        (2, "scale", float("nan"), r"Z scale is nan; it must be a positive number\."),
        (0, "scale", float("inf"), r"X scale is inf; it must be a positive number\."),
        (1, "offset", float("nan"), r"Y offset is nan; it must be a finite number\."),
        (1, "offset", float("inf"), r"Y offset is inf; it must be a finite number\."),
    ],
)
def test_a_scale_or_offset_off_the_grid_is_one_sentence_and_exit_2(tmp_path, axis, field, value, pattern):
    path = write_las(tmp_path / "bad.las", terrain_xyz(2000))
    _patch(path, (SCALE_AT if field == "scale" else OFFSET_AT) + 8 * axis, "<d", value)
    with pytest.raises(SourceError, match=pattern):
        open_source(str(path))
    r = _build_cli(path, tmp_path / "bad.pcvr")
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().count("\n") == 0 and "Warning" not in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert __import__("re").search(pattern, r.stderr), r.stderr
    assert not (tmp_path / "bad.pcvr").exists()


@pytest.mark.parametrize(
    "name,points,version",
    [("las", 50_000, "1.2"), ("las14", 50_000, "1.4"), ("laz", 50_000, "1.2"), ("laz_chunks", 120_000, "1.2")],
)
def test_a_header_counting_fewer_points_than_the_file_holds_is_refused(tmp_path, name, points, version):
    """Refused, not built from either count: a stale header's bounds and return counts are stale
    too, and whether the extra records are data or leftovers only the writer knows."""
    ext = "laz" if name.startswith("laz") else "las"
    path = write_las(tmp_path / f"few.{ext}", terrain_xyz(points), version=version)
    _declare_count(path, 10_000)
    with pytest.raises(SourceError) as e:
        open_source(str(path))
    msg = str(e.value)
    assert msg == (
        f"{path}: its header declares 10,000 points but the file holds {points:,}, "
        "so the header is stale; rewrite it (e.g. las2las) before building."
    )
    r = _build_cli(path, tmp_path / "few.pcvr")
    assert r.returncode == 2 and r.stderr.strip() == f"pcvr build: {msg}", r.stderr


@pytest.mark.parametrize("ext", ["las", "laz"])
def test_a_header_counting_exactly_what_the_file_holds_still_builds(tmp_path, ext):
    path = write_las(tmp_path / f"ok.{ext}", terrain_xyz(120_000))
    assert open_source(str(path)).info.point_count == 120_000
    with open(path, "ab") as fh:
        fh.write(b"\0" * 7)  # trailing padding shorter than a record is not a point
    assert len(read_all(open_source(str(path)))) == 120_000


@pytest.mark.parametrize(
    "scale,offset",
    [
        ((1e-7, 1e-7, 1e-7), (0.0, 0.0, 0.0)),  # the finest grid LAS writers use (degrees)
        ((1000.0, 1000.0, 1000.0), (0.0, 0.0, 0.0)),  # a coarse one
        ((0.001, 0.001, 0.001), (1e8, -1e8, 1e8)),  # offsets at 1e8 m
        ((0.01, 0.01, 0.01), (0.0, 0.0, 0.0)),
    ],
)
def test_extreme_scales_and_offsets_keep_every_integer(tmp_path, scale, offset):
    rng = np.random.default_rng(3)
    xyz = rng.integers(-(2**31), 2**31 - 1, (3000, 3), dtype=np.int64)  # the whole int32 range
    path = write_las(tmp_path / "x.las", xyz, scale=scale, offset=offset)
    out = tmp_path / "x.pcvr"
    build_dataset([str(path)], str(out), leaf_size=500)
    with open_dataset(out) as ds:
        got = np.concatenate([ds.node_xyz_int(v) for v in range(len(ds.nodes))]).astype(np.int64)
        assert tuple(ds.meta.scale) == scale and tuple(ds.meta.offset) == offset
        assert (ds.nodes.bbox_min <= ds.nodes.bbox_max).all()
    key = lambda a: a[np.lexsort(a.T[::-1])]  # noqa: E731
    np.testing.assert_array_equal(key(got), key(xyz))


# ---- headers the fuzzer (bench/fuzz.py) found wanting: refused before laspy reads what is not there


def _las(tmp_path, version="1.2", point_format=3):
    path = write_las(
        tmp_path / "in.las", terrain_xyz(500), version=version, point_format=point_format, wkt='GEOGCS["WGS 84"]'
    )
    return path, bytearray(path.read_bytes())


def _refused(path, pattern):
    with pytest.raises(SourceError, match=pattern) as e:
        read_all(open_source(str(path)))
    assert str(path) in str(e.value) and "\n" not in str(e.value)


def test_a_vlr_count_beyond_the_header_room_is_refused_at_once(tmp_path):
    """3,120,562,177 VLRs declared: laspy would read empty records past the end for hours."""
    path, data = _las(tmp_path)
    struct.pack_into("<I", data, 100, 3_120_562_177)
    path.write_bytes(bytes(data))
    _refused(path, r"declares 3,120,562,177 VLRs but there are \d+ bytes between the header and the point data")


def test_an_evlr_count_beyond_the_file_is_refused(tmp_path):
    path, data = _las(tmp_path, version="1.4", point_format=6)
    struct.pack_into("<QI", data, 235, 300, 4_000_000_000)
    path.write_bytes(bytes(data))
    _refused(path, r"declares 4,000,000,000 extended VLRs at byte 300")


@pytest.mark.parametrize("offset", [1e300, -3.4798654746281124e16])
def test_an_offset_too_large_for_the_grid_is_refused(tmp_path, offset):
    """Such a file built a dataset whose splits --check rejected: every y collapsed onto the offset."""
    path, data = _las(tmp_path)
    struct.pack_into("<d", data, 163, offset)
    path.write_bytes(bytes(data))
    _refused(path, r"the header's y offset .* is too large for its scale 0\.01")


def test_a_large_offset_that_holds_the_grid_still_reads(tmp_path):
    path, data = _las(tmp_path)
    struct.pack_into("<d", data, 163, 6_000_000.0)  # a UTM northing
    path.write_bytes(bytes(data))
    assert len(read_all(open_source(str(path)))) == 500


def test_a_vlr_description_that_is_not_utf8_builds(tmp_path):
    """laspy hands such a description over as bytes, and writing meta.json raised a TypeError."""
    import json

    from services.loader.build import build_dataset

    path, data = _las(tmp_path)
    data[227 + 22 + 5] = 0xE9  # inside the first VLR's description
    path.write_bytes(bytes(data))
    build_dataset([str(path)], str(tmp_path / "out.pcvr"), leaf_size=256)
    vlrs = json.loads((tmp_path / "out.pcvr" / "meta.json").read_text())["build"]["crs_vlrs"]
    assert "\ufffd" in vlrs[0]["description"]


def test_record_bytes_beyond_the_point_format_are_not_an_attribute(tmp_path):
    """Point format 0 in a header whose records are 34 bytes long: laspy shows the 14 bytes it has
    no descriptor for as an array per point, which Arrow could not store (ArrowInvalid)."""
    from services.loader.build import build_dataset

    path, data = _las(tmp_path)
    data[104] = 0
    path.write_bytes(bytes(data))
    source = open_source(str(path))
    assert all(np.asarray(v).ndim == 1 for v in source.decode(read_all(source)).values())
    report = build_dataset([str(path)], str(tmp_path / "out.pcvr"), leaf_size=256)
    assert report.points == 500
