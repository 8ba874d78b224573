"""Every bad input is one sentence naming the file -- from the API and from `pcvr build`."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from services.loader.sources import SourceError, open_source

from .float_fixtures import cloud, read_all, write_e57, write_ply

PCVR = str(Path(sys.executable).with_name("pcvr"))


def _ply_binary_truncated(d: Path) -> Path:
    write_ply(d / "t.ply", cloud(100))
    data = (d / "t.ply").read_bytes()
    (d / "t.ply").write_bytes(data[:-50])
    return d / "t.ply"


def _ply_ascii_short(d: Path) -> Path:
    write_ply(d / "s.ply", cloud(10), text=True)
    lines = (d / "s.ply").read_bytes().splitlines(keepends=True)
    (d / "s.ply").write_bytes(b"".join(lines[:-3]))  # header says 10, file has 7
    return d / "s.ply"


def _ply_zero(d: Path) -> Path:
    write_ply(d / "z.ply", cloud(0))
    return d / "z.ply"


def _ply_no_z(d: Path) -> Path:
    v = np.zeros(3, dtype=[("x", "f4"), ("y", "f4"), ("w", "f4")])
    write_ply(d / "noz.ply", v)
    return d / "noz.ply"


def _ply_ascii_bad_value(d: Path) -> Path:
    (d / "b.ply").write_text(
        "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
        "property float z\nend_header\n1 2 3\n4 five 6\n"
    )
    return d / "b.ply"


def _ply_ascii_wrong_count(d: Path) -> Path:
    (d / "c.ply").write_text(
        "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
        "property float z\nend_header\n1 2 3\n4 6\n"
    )
    return d / "c.ply"


def _ply_garbage_header(d: Path) -> Path:
    (d / "g.ply").write_bytes(b"ply\nformat klingon 9.0\nend_header\n")
    return d / "g.ply"


def _csv(name: str, text: str):
    def make(d: Path) -> Path:
        (d / name).write_text(text)
        return d / name

    return make


def _e57_truncated(d: Path) -> Path:
    write_e57(d / "x.e57", [{"points": np.random.default_rng(0).random((2000, 3))}])
    data = (d / "x.e57").read_bytes()
    (d / "x.e57").write_bytes(data[: len(data) * 2 // 3])
    return d / "x.e57"


CASES = {
    "missing": (lambda d: d / "nope.ply", r"nope\.ply: no such file\."),
    "unknown format": (_csv("cloud.foo", "1 2 3\n"), r"cloud\.foo: unknown point cloud format '\.foo'"),
    "directory": (lambda d: (d / "dir.ply").mkdir() or d / "dir.ply", r"dir\.ply: not a regular file\."),
    "ply truncated binary": (_ply_binary_truncated, r"t\.ply: truncated: the header declares 100 vertices"),
    "ply header/count mismatch": (
        _ply_ascii_short,
        r"s\.ply: truncated: the header declares 10 vertices but the file ends after 7\.",
    ),
    "ply zero points": (_ply_zero, r"z\.ply: the PLY header declares zero vertices\."),
    "ply no z": (_ply_no_z, r"noz\.ply: its vertex element has no 'z' property\."),
    "ply non-numeric": (_ply_ascii_bad_value, r"b\.ply: line 9 has a non-numeric value 'five'\."),
    "ply wrong value count": (_ply_ascii_wrong_count, r"c\.ply: line 9 has 2 values, expected 3\."),
    "ply bad header": (_ply_garbage_header, r"g\.ply: unreadable PLY header \(.+\)\."),
    "not ply": (_csv("fake.ply", "hello\n"), r"fake\.ply: not a PLY file"),
    "csv empty": (_csv("e.csv", ""), r"e\.csv: contains no points \(no data lines\)\."),
    "csv header only": (_csv("h.csv", "x,y,z\n"), r"h\.csv: contains no points \(only a header line\)\."),
    "csv non-numeric": (
        _csv("n.csv", "1,2,3\n4,5,6\n7,8,nine\n"),
        r"n\.csv: line 3, column 3 has a non-numeric value 'nine'\.",
    ),
    "csv short line": (
        _csv("s.csv", "1,2,3\n4,5,6\n7,8,9\n1,2,3\n4,5\n6,7,8\n"),
        r"s\.csv: line 5 has 2 values where 3 were expected \('4,5'\)\.",
    ),
    "xyz stray line": (
        _csv("st.xyz", "1 2 3\n4 5 6\n\n7 8 9\nstray\n1 2 3\n"),
        r"st\.xyz: line 5 has 1 value where 3 were expected \('stray'\)\.",
    ),
    "csv two columns": (_csv("two.csv", "1,2\n3,4\n"), r"two\.csv: no delimiter .* three or more columns\."),
    "csv all nan": (
        _csv("nan.csv", "x,y,z\nnan,1,1\n1,nan,1\n"),
        r"nan\.csv: contains no points with finite coordinates\.",
    ),
    "csv binary": (lambda d: (d / "bin.xyz").write_bytes(b"\0\1\2" * 100) and d / "bin.xyz", r"bin\.xyz: is binary"),
    "e57 truncated": (
        _e57_truncated,
        r"x\.e57: its E57 header gives a length of \d+ bytes, the file has \d+ \(truncated\)",
    ),
}


@pytest.mark.parametrize("case", list(CASES))
def test_bad_input_is_one_sentence(tmp_path, case):
    make, pattern = CASES[case]
    path = make(tmp_path)
    with pytest.raises(SourceError) as e:
        read_all(open_source(str(path)))
    msg = str(e.value)
    assert str(path) in msg
    assert msg.endswith(".") and "\n" not in msg
    assert __import__("re").search(pattern, msg), msg


@pytest.mark.parametrize(
    "case", ["missing", "ply header/count mismatch", "csv non-numeric", "e57 truncated", "unknown format"]
)
def test_cli_exits_non_zero_with_one_line(tmp_path, case):
    make, pattern = CASES[case]
    path = make(tmp_path)
    r = subprocess.run(
        [PCVR, "build", str(path), "-o", str(tmp_path / "out.pcvr"), "--quiet"],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "PYTHONWARNINGS": "ignore"},
    )
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert lines[0].startswith("pcvr build: ") and __import__("re").search(pattern, lines[0])
    assert not (tmp_path / "out.pcvr").exists()
