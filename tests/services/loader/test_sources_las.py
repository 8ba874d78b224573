"""LAS headers the fuzzer (bench/fuzz.py) found wanting: each refused in one sentence naming the
file, before laspy reads records the file does not have."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from services.loader.sources import SourceError, open_source

from .float_fixtures import read_all
from .las_fixtures import terrain_xyz, write_las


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


@pytest.mark.parametrize("offset", [np.inf, np.nan])
def test_a_non_finite_offset_is_refused(tmp_path, offset):
    """An infinite y offset was refused as 'its points do not fit the shared 32-bit grid of the
    tiles', after a RuntimeWarning on stderr."""
    path, data = _las(tmp_path)
    struct.pack_into("<d", data, 163, offset)
    path.write_bytes(bytes(data))
    _refused(path, r"the header's y offset is (inf|nan), not a finite number\.")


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
