"""PLY reader on real files: ascii and binary (both byte orders), float and double coordinates."""

from __future__ import annotations

import numpy as np
import pytest

from services.loader.sources import SourceError, open_source
from services.loader.sources.ply import PlySource

from .float_fixtures import cloud, read_all, world, write_ply

LAYOUTS = [(True, "="), (False, "<"), (False, ">")]


@pytest.mark.parametrize("coord", ["f4", "f8"])
@pytest.mark.parametrize("text,order", LAYOUTS)
def test_reads_every_layout_exactly(tmp_path, text, order, coord):
    v = cloud(700, coord=coord)
    path = tmp_path / "c.ply"
    write_ply(path, v, text=text, byte_order=order)
    src = open_source(str(path))
    assert isinstance(src, PlySource)
    kind = "ascii" if text else ("binary_little_endian" if order == "<" else "binary_big_endian")
    assert src.info.format == f"PLY {kind}"
    assert src.info.point_count == 700
    assert src.info.scale == (0.001, 0.001, 0.001)
    want = np.stack([v["x"], v["y"], v["z"]], axis=1).astype(np.float64)
    assert src.info.offset == tuple(float(np.floor(want[:, a].min())) for a in range(3))
    assert src.info.rgb_bits == 8
    assert [a.name for a in src.attributes] == ["red", "green", "blue", "intensity", "classification", "quality"]
    raw = read_all(src, 256)
    assert len(raw) == 700 and src.dropped_nonfinite == 0
    assert np.abs(world(src, raw) - want).max() <= 0.0005 + 1e-9
    cols = src.decode(raw)
    assert cols["red"].dtype == np.uint16 and np.array_equal(cols["red"], v["red"])
    assert np.array_equal(cols["intensity"], v["intensity"])
    assert cols["classification"].dtype == np.uint8 and np.array_equal(cols["classification"], v["classification"])
    np.testing.assert_allclose(cols["quality"], v["quality"], rtol=1e-6)


def test_chunks_are_bounded_and_re_iterable(tmp_path):
    path = tmp_path / "c.ply"
    write_ply(path, cloud(1000))
    src = open_source(str(path))
    first = list(src.chunks(300))
    assert [len(c) for c in first] == [300, 300, 300, 100]
    again = np.concatenate(list(src.chunks(1000)))
    assert np.array_equal(np.concatenate(first), again)


def test_ushort_colour_is_16_bit_and_float_colour_is_rescaled(tmp_path):
    v = np.zeros(4, dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("red", "u2"), ("green", "u2"), ("blue", "u2")])
    v["x"] = [0, 1, 2, 3]
    v["red"] = [0, 1000, 40000, 65535]
    write_ply(tmp_path / "u.ply", v)
    src = open_source(str(tmp_path / "u.ply"))
    assert src.info.rgb_bits == 16
    assert src.decode(read_all(src))["red"].tolist() == [0, 1000, 40000, 65535]

    f = np.zeros(3, dtype=[("x", "f8"), ("y", "f8"), ("z", "f8"), ("r", "f4"), ("g", "f4"), ("b", "f4")])
    f["r"] = [0.0, 0.5, 1.0]
    write_ply(tmp_path / "f.ply", f, text=True)
    src = open_source(str(tmp_path / "f.ply"))
    assert src.info.rgb_bits == 16
    assert src.decode(read_all(src))["red"].tolist() == [0, 32768, 65535]


def test_nonfinite_rows_are_dropped_and_counted(tmp_path):
    v = cloud(50)
    v["x"][3] = np.nan
    v["z"][10] = np.inf
    v["y"][49] = -np.inf
    write_ply(tmp_path / "n.ply", v)
    src = open_source(str(tmp_path / "n.ply"))
    raw = read_all(src, 16)
    assert len(raw) == 47 and src.dropped_nonfinite == 3
    keep = np.ones(50, bool)
    keep[[3, 10, 49]] = False
    assert np.array_equal(src.decode(raw)["intensity"], v["intensity"][keep])
    read_all(src)  # a second pass counts afresh
    assert src.dropped_nonfinite == 3


def test_strict_refuses_the_first_nonfinite_row(tmp_path):
    v = cloud(50)
    v["x"][7] = np.nan
    write_ply(tmp_path / "n.ply", v, text=True)
    src = open_source(str(tmp_path / "n.ply"), strict=True)
    with pytest.raises(SourceError, match=r"n\.ply: point 8 has a NaN or infinite coordinate"):
        read_all(src)


def test_scale_option_and_int32_range(tmp_path):
    v = cloud(20)
    write_ply(tmp_path / "c.ply", v)
    src = open_source(str(tmp_path / "c.ply"), scale=0.01)
    assert src.info.scale == (0.01, 0.01, 0.01)
    assert np.abs(world(src, read_all(src))[:, 0] - v["x"]).max() <= 0.005 + 1e-9
    wide = cloud(20)
    wide["x"][5] = wide["x"][0] + 5_000_000.0  # 5,000 km: beyond the 1 mm int32 grid
    write_ply(tmp_path / "w.ply", wide)
    with pytest.raises(SourceError, match=r"w\.ply: coordinates span more than the 32-bit grid"):
        read_all(open_source(str(tmp_path / "w.ply")))
    assert len(read_all(open_source(str(tmp_path / "w.ply"), scale=0.01))) == 20


def test_vertices_after_another_element(tmp_path):
    cam = np.zeros(2, dtype=[("view_px", "f4"), ("view_py", "f4")])
    v = cloud(30)
    for text in (True, False):
        write_ply(tmp_path / "e.ply", v, text=text, before=("camera", cam))
        src = open_source(str(tmp_path / "e.ply"))
        assert np.array_equal(src.decode(read_all(src))["intensity"], v["intensity"])


def test_build_a_dataset_from_ply(tmp_path):
    from protocol.dataset import open_dataset
    from services.loader.build import build_dataset

    v = cloud(3000)
    write_ply(tmp_path / "c.ply", v)
    build_dataset([str(tmp_path / "c.ply")], str(tmp_path / "c.pcvr"), leaf_size=500)
    with open_dataset(tmp_path / "c.pcvr") as ds:
        assert ds.meta.point_count == 3000 and ds.meta.node_count > 1
        assert ds.meta.source_format == "PLY binary_little_endian" and ds.meta.rgb_bits == 8
        xs = np.concatenate([ds.node_xyz_world(i)[:, 0] for i in range(len(ds.nodes))])
        assert np.abs(np.sort(xs) - np.sort(v["x"])).max() <= 0.0005 + 1e-9


def test_ascii_errors_name_the_line_across_blocks(tmp_path):
    v = cloud(20_000)
    write_ply(tmp_path / "a.ply", v, text=True)
    lines = (tmp_path / "a.ply").read_bytes().split(b"\n")
    header = lines.index(b"end_header") + 1
    lines[header + 12_345] = b"1 2 3 4 5 6 7 x"  # vertex 12,346
    (tmp_path / "a.ply").write_bytes(b"\n".join(lines))
    with pytest.raises(SourceError, match=rf"a\.ply: line {header + 12_346:,} has a non-numeric value 'x'\."):
        read_all(open_source(str(tmp_path / "a.ply")), 3_000)


def test_tiles_at_an_odd_scale_share_one_grid(tmp_path):
    from protocol.dataset import open_dataset
    from services.loader.build import build_dataset

    a, b = cloud(400, seed=1), cloud(400, seed=2)
    b["x"] += 778.7  # the neighbouring tile (778 m: not 3 m steps)
    write_ply(tmp_path / "a.ply", a)
    write_ply(tmp_path / "b.ply", b)
    offs = [open_source(str(tmp_path / f"{t}.ply"), scale=0.003).info.offset for t in "ab"]
    assert all(abs(o / 3.0 - round(o / 3.0)) < 1e-9 for off in offs for o in off)  # multiples of 3 m
    build_dataset([str(tmp_path / "a.ply"), str(tmp_path / "b.ply")], str(tmp_path / "ab.pcvr"), scale=0.003)
    with open_dataset(tmp_path / "ab.pcvr") as ds:
        assert ds.meta.point_count == 800 and ds.meta.scale == (0.003, 0.003, 0.003)


def _no_numpy_warnings(path):
    """Refused in a sentence or read, with no RuntimeWarning (which `pcvr build` would print
    above its one line)."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        try:
            read_all(open_source(str(path)))
        except SourceError as exc:
            return str(exc)
    return None


def test_coordinates_that_overflow_the_grid_are_refused_without_a_warning(tmp_path):
    v = cloud(20)
    v["x"][3] = 1e308  # / 0.001 overflows to inf
    write_ply(tmp_path / "big.ply", v)
    assert "coordinates span more than the 32-bit grid" in _no_numpy_warnings(tmp_path / "big.ply")


def test_misaligned_binary_vertices_read_without_a_warning(tmp_path):
    """Found by the fuzzer: bytes inserted after end_header shift every double, and converting
    the garbage warned twice on stderr."""
    write_ply(tmp_path / "shift.ply", cloud(200))
    data = (tmp_path / "shift.ply").read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    (tmp_path / "shift.ply").write_bytes(data[:end] + bytes(range(1, 48)) + data[end:-47])
    _no_numpy_warnings(tmp_path / "shift.ply")


def test_a_negative_vertex_count_is_one_sentence(tmp_path):
    """Was numpy's 'negative dimensions are not allowed' as a traceback."""
    write_ply(tmp_path / "neg.ply", cloud(20))
    data = (tmp_path / "neg.ply").read_bytes().replace(b"element vertex 20\n", b"element vertex -1\n")
    (tmp_path / "neg.ply").write_bytes(data)
    with pytest.raises(SourceError, match=r"neg\.ply: the PLY header declares -1 vertices\."):
        open_source(str(tmp_path / "neg.ply"))
