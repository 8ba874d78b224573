"""XYZ/TXT/CSV/PTS reader on real files: dialects, headers, column mapping, NaN rows, streaming."""

from __future__ import annotations

import numpy as np
import pytest

from services.loader.sources import SourceError, open_source
from services.loader.sources.text import TextSource

from .float_fixtures import cloud, read_all, world


def _rows(v: np.ndarray, cols: list[str], fmt: str = "{:.3f}") -> list[list[str]]:
    return [[fmt.format(r[c]) if v.dtype[c].kind == "f" else str(r[c]) for c in cols] for r in v]


@pytest.mark.parametrize("delim,ext", [(",", ".csv"), (";", ".txt"), ("\t", ".txt"), (" ", ".xyz")])
@pytest.mark.parametrize("header", [True, False])
def test_delimiters_with_and_without_header(tmp_path, delim, ext, header):
    v = cloud(400)
    cols = ["x", "y", "z", "red", "green", "blue"]
    lines = ([delim.join(["X", "Y", "Z", "R", "G", "B"])] if header else []) + [delim.join(r) for r in _rows(v, cols)]
    path = tmp_path / f"p{ext}"
    path.write_text("\n".join(lines) + "\n")
    src = open_source(str(path))
    assert isinstance(src, TextSource)
    kind = {",": "comma", ";": "semicolon", "\t": "tab", " ": "space"}[delim]
    assert src.info.format == f"text ({kind}-separated{', header' if header else ''})"
    assert src.info.point_count == -1
    assert [a.name for a in src.attributes] == ["red", "green", "blue"]
    raw = read_all(src)
    want = np.round(np.stack([v["x"], v["y"], v["z"]], axis=1), 3)
    assert np.abs(world(src, raw) - want).max() < 1e-6
    assert np.array_equal(src.decode(raw)["green"], v["green"]) and src.info.rgb_bits == 8


def test_header_names_map_to_las_dimensions(tmp_path):
    v = cloud(30)
    lines = ["Easting,Northing,Elevation,Intensity,Classification,Quality"]
    lines += [",".join(r) for r in _rows(v, ["x", "y", "z", "intensity", "classification", "quality"], "{:.4f}")]
    (tmp_path / "h.csv").write_text("\n".join(lines))
    src = open_source(str(tmp_path / "h.csv"))
    assert [(a.name, a.dtype) for a in src.attributes] == [
        ("intensity", np.dtype("u2")),
        ("classification", np.dtype("u1")),
        ("quality", np.dtype("f8")),
    ]
    cols = src.decode(read_all(src))
    assert np.array_equal(cols["intensity"], v["intensity"])
    assert np.array_equal(cols["classification"], v["classification"])


def test_irregular_spacing_comments_and_pts_count(tmp_path):
    text = (
        "# exported by a scanner\n// more comment\n3\n  10.0   20.0  30.0 -5  1 2 3\n"
        "  11.5   21.0  31.0 100 4 5 6\n 12.0 22.0 32.0 7 7 8 9\n"
    )
    (tmp_path / "s.pts").write_text(text)
    src = open_source(str(tmp_path / "s.pts"))
    assert src.info.point_count == 3  # the PTS count line
    raw = read_all(src)
    assert world(src, raw).tolist() == [[10.0, 20.0, 30.0], [11.5, 21.0, 31.0], [12.0, 22.0, 32.0]]
    cols = src.decode(raw)
    assert cols["intensity"].tolist() == [0, 100, 7]  # clipped into LAS's unsigned range
    assert cols["blue"].tolist() == [3, 6, 9]


def test_columns_option_by_position_and_by_index(tmp_path):
    (tmp_path / "c.txt").write_text("7 1.0 2.0 3.0 42\n8 4.0 5.0 6.0 43\n9 7.0 8.0 9.0 44\n")
    src = open_source(str(tmp_path / "c.txt"), columns="_,x,y,z,classification")
    raw = read_all(src)
    assert world(src, raw)[:, 2].tolist() == [3.0, 6.0, 9.0]
    assert src.decode(raw)["classification"].tolist() == [42, 43, 44]
    src = open_source(str(tmp_path / "c.txt"), columns="x=3,y=2,z=1,user_data=0")
    raw = read_all(src)
    assert world(src, raw)[:, 0].tolist() == [3.0, 6.0, 9.0]
    assert src.decode(raw)["user_data"].tolist() == [7, 8, 9]
    with pytest.raises(SourceError, match=r"c\.txt: columns option 'z=9' points past the 5 columns"):
        open_source(str(tmp_path / "c.txt"), columns="x=0,y=1,z=9")


def test_nan_inf_and_empty_coordinates_are_dropped(tmp_path):
    (tmp_path / "n.csv").write_text("x,y,z\n1,2,3\nnan,2,3\n4,inf,6\n7,8,\n-inf,1,1\n9,9,9\n")
    src = open_source(str(tmp_path / "n.csv"))
    raw = read_all(src)
    assert world(src, raw).tolist() == [[1.0, 2.0, 3.0], [9.0, 9.0, 9.0]]
    assert src.dropped_nonfinite == 4
    with pytest.raises(SourceError, match=r"n\.csv: point 2 has a NaN or infinite coordinate \(strict mode\)"):
        read_all(open_source(str(tmp_path / "n.csv"), strict=True))


def test_large_file_streams_in_bounded_chunks(tmp_path):
    n = 200_000
    rng = np.random.default_rng(1)
    xyz = np.round(rng.random((n, 3)) * 1000 + [600000, 5100000, 100], 3)
    np.savetxt(tmp_path / "big.csv", xyz, fmt="%.3f", delimiter=",")
    src = open_source(str(tmp_path / "big.csv"))
    sizes = [len(c) for c in src.chunks(30_000)]
    assert sum(sizes) == n and max(sizes) <= 30_000 and len(sizes) >= 7
    assert np.abs(world(src, read_all(src)) - xyz).max() < 1e-6


def test_non_numeric_value_is_one_sentence(tmp_path):
    (tmp_path / "b.csv").write_text("1,2,3\n4,5,6\n7,eight,9\n")
    with pytest.raises(SourceError) as e:
        read_all(open_source(str(tmp_path / "b.csv")))
    assert str(e.value) == f"{tmp_path / 'b.csv'}: line 3, column 2 has a non-numeric value 'eight'."
    (tmp_path / "w.xyz").write_text(" 1 2 3\n 4  5 6\n 7 x 9\n")
    with pytest.raises(SourceError, match=r"w\.xyz: line 3 has a non-numeric value 'x'"):
        read_all(open_source(str(tmp_path / "w.xyz")))


def test_line_numbers_stay_right_across_blocks(tmp_path):
    n = 50_000
    rows = [f"  {i}.5   {i % 97}.25  {i % 13}.0" for i in range(n)]
    rows[31_234] = "  1.0  oops  2.0"
    rows.insert(20_000, "")  # a blank line is skipped, still counted
    (tmp_path / "a.xyz").write_text("# header comment\n" + "\n".join(rows) + "\n")
    with pytest.raises(SourceError, match=r"a\.xyz: line 31,237 has a non-numeric value 'oops'\."):
        read_all(open_source(str(tmp_path / "a.xyz")), 7_000)  # the offset probe may find it first
    rows[31_235] = "  1.0  2.0  3.0"  # the bad line, after the blank one moved it
    (tmp_path / "b.xyz").write_text("\n".join(rows) + "\n")
    src = open_source(str(tmp_path / "b.xyz"))
    raw = read_all(src, 7_000)
    assert len(raw) == n and world(src, raw)[31_234].tolist() == [1.0, 2.0, 3.0]
    assert world(src, raw)[-1].tolist() == [float(n - 1) + 0.5, (n - 1) % 97 + 0.25, float((n - 1) % 13)]


def test_cloudcompare_comment_header_and_decimal_commas(tmp_path):
    (tmp_path / "cc.txt").write_text("//X,Y,Z,R,G,B,Intensity\n1.0,2.0,3.0,10,20,30,0.5\n4.0,5.0,6.0,40,50,60,0.25\n")
    src = open_source(str(tmp_path / "cc.txt"))
    assert [a.name for a in src.attributes] == ["red", "green", "blue", "intensity"]  # not the PTS order
    cols = src.decode(read_all(src))
    assert cols["blue"].tolist() == [30, 60] and cols["intensity"].tolist() == [32768, 16384]
    (tmp_path / "eu.csv").write_text("x;y;z;intensity\n1,5;2,25;3,0;7\n4,5;5,75;6,0;8\n")
    src = open_source(str(tmp_path / "eu.csv"))
    raw = read_all(src)
    assert world(src, raw).tolist() == [[1.5, 2.25, 3.0], [4.5, 5.75, 6.0]]
    assert src.decode(raw)["intensity"].tolist() == [7, 8]
