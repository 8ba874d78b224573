"""`pcvr bench fuzz --minutes N`: mutated inputs against `pcvr build` and damaged datasets
against `pcvr info --check` and the loader's reads, with hypothesis.

The contract every case is held to: a build either writes a dataset that passes
`pcvr info --check`, or exits 2 with one line on stderr that names the input file, and leaves
nothing behind (no ``.partial-*`` tree, no half-written target); `info --check` exits 0, 1 (the
problems listed) or 2 (one line naming the dataset); the loader's reads of a damaged dataset
raise only :class:`DatasetError`. Never a traceback, a hang (each case is bounded in time) or a
crash. A case that breaks the contract is a :class:`Defect`.

Why mutate real files: a file written by laspy/plyfile passes every check, so each mutation
(a header field set to a boundary value, a VLR length, a bit flip, a truncation) probes one
check at a time. The test suite runs the same targets bounded and derandomized
(tests/bench/test_fuzz.py); this benchmark runs them for minutes and reports what it found.

E57 runs in a child process (:mod:`bench.isolated`): pye57 is C++, so a malformed file could end
the interpreter with a signal, which is a ``crash`` defect there, not the end of the fuzzer; its
mutations keep the page checksums good (:mod:`bench.e57_mutations`) so they reach past libE57's
checksum test.

Known elsewhere: LAS headers with a non-positive or non-finite scale, or header point counts
that disagree with the file, are issue 12's (fixed on its own branch); a defect on such a header
is counted as ``known`` here, not reported.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

CASE_SECONDS = 10.0  # a case running longer is a hang (a good one takes well under a second)
BUILD_ARGS = ("-q", "--workers", "1", "--leaf-size", "256")


class Defect(Exception):
    """An outcome the contract forbids; ``signature`` groups the same fault found twice."""

    def __init__(self, kind: str, detail: str, where: str = ""):
        super().__init__(f"{kind}: {detail}" + (f" (at {where})" if where else ""))
        self.kind, self.detail, self.where = kind, detail, where

    @property
    def signature(self) -> str:
        return f"{self.kind} {self.where or self.detail[:80]}"


class _Hang(BaseException):
    """Raised by the alarm in the case's thread; a BaseException so ``except Exception`` in the
    code under test does not swallow it."""


def pcvr(argv: list[str], timeout_s: float = CASE_SECONDS) -> tuple[int, str, str]:
    """``pcvr ARGV`` in this process: (exit status, stdout, stderr). An exception that escapes
    the CLI (a traceback for the user) or a run past ``timeout_s`` is a Defect."""
    from services.launcher.cli import main

    out, err = io.StringIO(), io.StringIO()

    def hang(signum, frame):
        raise _Hang

    old_alarm = signal.signal(signal.SIGALRM, hang)
    old_term = signal.getsignal(signal.SIGTERM)
    signal.setitimer(signal.ITIMER_REAL, timeout_s)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            rc = main(argv)
    except _Hang:
        raise Defect("hang", f"pcvr {argv[0]} ran past {timeout_s:g} s") from None
    except BaseException as exc:  # what the user would see as a traceback
        frame = traceback.extract_tb(exc.__traceback__)[-1]
        where = f"{Path(frame.filename).name}:{frame.lineno}"
        raise Defect("traceback", f"pcvr {argv[0]} raised {type(exc).__name__}: {exc}", where) from exc
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old_alarm)
        signal.signal(signal.SIGTERM, old_term)
    return rc, out.getvalue(), err.getvalue()


def one_sentence(stderr: str, names: str, what: str) -> None:
    """A refusal is one line on stderr naming the file."""
    lines = [ln for ln in stderr.strip().splitlines() if ln.strip()]
    if len(lines) != 1 or "Traceback" in stderr:
        raise Defect("message", f"{what} refused with {len(lines)} lines on stderr: {stderr.strip()[:300]!r}")
    if names not in lines[0]:
        raise Defect("message", f"{what}'s refusal does not name {names}: {lines[0]!r}")


def check_build(inp: Path, work: Path, extra: tuple[str, ...] = ()) -> str:
    """Build ``inp`` into ``work/out.pcvr``: 'built' (and it passes --check) or 'refused' in one
    line naming the file (or the option, for a bad option value)."""
    out = work / "out.pcvr"
    rc, _, err = pcvr(["build", str(inp), "-o", str(out), *BUILD_ARGS, *extra])
    left = sorted(p.name for p in work.iterdir() if ".partial-" in p.name or ".old-" in p.name)
    if left:
        raise Defect("left behind", f"pcvr build (exit {rc}) left {left[0]}")
    if rc == 0:
        rc2, so, se = pcvr(["info", "--check", str(out)])
        if rc2 != 0:
            raise Defect("unsound build", f"a built dataset fails --check (exit {rc2}): {(so + se).strip()[:300]!r}")
        return "built"
    if rc != 2:
        raise Defect("status", f"pcvr build exited {rc}: {err.strip()[:300]!r}")
    if out.exists():
        raise Defect("left behind", "a refused build left its target")
    options = [o for o in extra if o.startswith("--") and o in err]
    one_sentence(err, options[0] if options else inp.name, "pcvr build")
    return "refused"


def check_dataset(ds: Path) -> str:
    """`pcvr info --check` and the loader's reads of a (damaged) dataset."""
    from protocol.dataset import COORDINATE_COLUMNS, Dataset, DatasetError

    rc, so, se = pcvr(["info", "--check", str(ds)])
    if rc == 2:
        one_sentence(se, ds.name, "pcvr info --check")
    elif rc == 1:
        problems = [ln for ln in so.splitlines() if ln.strip() and not ln.startswith("note:")]
        if not problems or "problem" not in se:
            raise Defect("message", f"--check exited 1 without naming a problem: {(so + se).strip()[:300]!r}")
    elif rc != 0:
        raise Defect("status", f"pcvr info --check exited {rc}: {se.strip()[:300]!r}")
    try:
        d = Dataset(ds)
    except DatasetError:
        return "refused" if rc == 2 else "problems"
    except Exception as exc:
        raise Defect("loader", f"Dataset() raised {type(exc).__name__}: {exc}", _where(exc)) from exc
    try:
        for node in range(len(d.nodes)):
            try:
                d.read_node(node, COORDINATE_COLUMNS)
            except DatasetError:
                pass
            except Exception as exc:
                raise Defect("loader", f"read_node raised {type(exc).__name__}: {exc}", _where(exc)) from exc
    finally:
        d.close()
    return {0: "sound", 1: "problems", 2: "refused"}[rc]


def _where(exc: BaseException) -> str:
    frame = traceback.extract_tb(exc.__traceback__)[-1]
    return f"{Path(frame.filename).name}:{frame.lineno}"


# -- mutations ----------------------------------------------------------------------------------
#: (op, position, argument); positions are taken modulo the file's size when applied.
POSITION = st.integers(0, 1 << 24)
BYTE_OPS = st.one_of(
    st.tuples(st.just("flip"), POSITION, st.integers(0, 7)),
    st.tuples(st.just("set"), POSITION, st.integers(0, 255)),
    st.tuples(st.just("truncate"), POSITION, st.just(0)),
    st.tuples(st.just("insert"), POSITION, st.binary(min_size=1, max_size=16)),
)


def apply_bytes(data: bytes, ops, hot: int | None = None) -> bytes:
    """``ops`` on ``data``; with ``hot`` positions fall in the first ``hot`` bytes (a header)."""
    b = bytearray(data)
    for op, pos, arg in ops:
        span = min(hot or len(b), len(b))
        if span == 0:
            break
        at = pos % span
        if op == "flip":
            b[at] ^= 1 << arg
        elif op == "set":
            b[at] = arg
        elif op == "truncate":
            del b[at:]
        else:
            b[at:at] = arg
    return bytes(b)


INTS = {
    "B": st.one_of(st.sampled_from([0, 1, 2, 3, 4, 5, 6, 7, 8, 10, 11, 127, 128, 255]), st.integers(0, 255)),
    "<H": st.one_of(st.sampled_from([0, 1, 54, 226, 227, 375, 65535]), st.integers(0, 0xFFFF)),
    "<I": st.one_of(st.sampled_from([0, 1, 2, 227, 375, 2**31 - 1, 2**32 - 1]), st.integers(0, 2**32 - 1)),
    "<Q": st.one_of(st.sampled_from([0, 1, 2**32, 2**63 - 1, 2**64 - 1]), st.integers(0, 2**64 - 1)),
    "<d": st.one_of(
        st.sampled_from([0.0, -0.0, 1e-300, 1e300, -1.0, 1e-9, 1e9, math.nan, math.inf, -math.inf]),
        st.floats(allow_nan=True, allow_infinity=True),
    ),
}

#: name -> (byte offset, struct format) of the LAS 1.0-1.4 public header block
LAS_FIELDS = {
    "version_minor": (25, "B"),
    "header_size": (94, "<H"),
    "offset_to_points": (96, "<I"),
    "vlr_count": (100, "<I"),
    "point_format": (104, "B"),
    "record_length": (105, "<H"),
    "legacy_point_count": (107, "<I"),
    "points_by_return_1": (111, "<I"),
    **{f"scale_{a}": (131 + 8 * i, "<d") for i, a in enumerate("xyz")},
    **{f"offset_{a}": (155 + 8 * i, "<d") for i, a in enumerate("xyz")},
    **{f"{m}_{a}": (179 + 16 * i + 8 * j, "<d") for i, a in enumerate("xyz") for j, m in enumerate(("max", "min"))},
    "evlr_start": (235, "<Q"),
    "evlr_count": (243, "<I"),
    "point_count_14": (247, "<Q"),
}
VLR_FIELDS = {"vlr_record_id": (18, "<H"), "vlr_record_length": (20, "<H")}  # relative to the first VLR
ISSUE_12_FIELDS = ("legacy_point_count", "points_by_return_1", "point_count_14", "scale_x", "scale_y", "scale_z")


def _field_ops(fields: dict):
    return st.sampled_from(sorted(fields)).flatmap(lambda k: st.tuples(st.just(k), INTS[fields[k][1]]))


def set_fields(data: bytes, ops, fields: dict, base: int = 0) -> bytes:
    b = bytearray(data)
    for name, value in ops:
        at, fmt = fields[name]
        at += base
        if at + struct.calcsize(fmt) <= len(b):
            struct.pack_into(fmt, b, at, value)
    return bytes(b)


def las_header_fields(data: bytes, names) -> dict:
    return {
        n: struct.unpack_from(LAS_FIELDS[n][1], data, LAS_FIELDS[n][0])[0]
        for n in names
        if LAS_FIELDS[n][0] + struct.calcsize(LAS_FIELDS[n][1]) <= len(data)
    }


def is_issue_12(seed: bytes, mutated: bytes) -> bool:
    """The header has a non-positive/non-finite scale or point counts other than the seed's."""
    if mutated[:4] != b"LASF":
        return False
    was, now = las_header_fields(seed, ISSUE_12_FIELDS), las_header_fields(mutated, ISSUE_12_FIELDS)
    scales = [now.get(f"scale_{a}", 1.0) for a in "xyz"]
    counts = [k for k in ("legacy_point_count", "points_by_return_1", "point_count_14") if was.get(k) != now.get(k)]
    return bool(counts) or not all(math.isfinite(s) and s > 0 for s in scales)


# -- seeds --------------------------------------------------------------------------------------
def _xyz(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x, y = rng.integers(0, 50_000, n), rng.integers(0, 50_000, n)
    return np.stack([x, y, (300 * np.sin(x / 5000)).astype(np.int64) + rng.integers(0, 50, n)], axis=1)


def write_las_seed(path: Path, n: int = 1500, point_format: int = 3, version: str = "1.2") -> bytes:
    """A small real LAS/LAZ (laspy) with a WKT VLR, so VLR fields have a record to mutate."""
    import laspy

    h = laspy.LasHeader(point_format=point_format, version=version)
    h.scales = np.array([0.01, 0.01, 0.01])
    h.offsets = np.array([500_000.0, 4_000_000.0, 0.0])
    h.vlrs.append(laspy.vlrs.known.WktCoordinateSystemVlr('PROJCS["WGS 84 / UTM zone 33N"]'))
    rec = laspy.ScaleAwarePointRecord.zeros(n, header=h)
    xyz = _xyz(n)
    rec.X, rec.Y, rec.Z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    rec.intensity = np.arange(n, dtype=np.uint16)
    rec.classification = (np.arange(n) % 7).astype(np.uint8)
    with laspy.open(str(path), mode="w", header=h) as w:
        w.write_points(rec)
    return path.read_bytes()


def write_ply_seed(path: Path, n: int = 600, text: bool = False) -> bytes:
    from plyfile import PlyData, PlyElement

    v = np.zeros(n, dtype=[("x", "f8"), ("y", "f8"), ("z", "f4"), ("red", "u1"), ("intensity", "u2")])
    xyz = _xyz(n, 1) / 100.0
    v["x"], v["y"], v["z"] = xyz[:, 0] + 500_000, xyz[:, 1], xyz[:, 2]
    v["red"], v["intensity"] = np.arange(n) % 256, np.arange(n)
    PlyData([PlyElement.describe(v, "vertex")], text=text).write(str(path))
    return path.read_bytes()


# -- targets ------------------------------------------------------------------------------------
@dataclass
class Target:
    """One kind of input: its seed, the strategy of cases over it, and how a case is checked."""

    name: str
    seed: Callable[[Path], object]
    cases: Callable[[object], st.SearchStrategy]
    check: Callable[[object, object, Path], str]  # (seed, case, work dir) -> outcome
    known: Callable[[object, object, Path], bool] = lambda seed, case, work: False


def _las_target(name: str, file: str, point_format: int, version: str) -> Target:
    def seed(d: Path) -> bytes:
        return write_las_seed(d / file, point_format=point_format, version=version)

    def cases(data: bytes) -> st.SearchStrategy:
        header_size = struct.unpack_from("<H", data, 94)[0]
        hot = struct.unpack_from("<I", data, 96)[0]
        return st.tuples(
            st.lists(_field_ops(LAS_FIELDS), max_size=3),
            st.lists(_field_ops(VLR_FIELDS), max_size=2),
            st.lists(BYTE_OPS, max_size=3),
            st.booleans(),  # byte ops in the header and VLRs (True) or anywhere
            st.just(header_size),
            st.just(hot),
        ).filter(lambda c: c[0] or c[1] or c[2])

    def mutate(data: bytes, case) -> bytes:
        fields, vlr, ops, in_header, header_size, hot = case
        b = set_fields(data, fields, LAS_FIELDS)
        b = set_fields(b, vlr, VLR_FIELDS, base=header_size)
        return apply_bytes(b, ops, hot=hot + 64 if in_header else None)

    def check(data: bytes, case, work: Path) -> str:
        (work / file).write_bytes(mutate(data, case))
        return check_build(work / file, work)

    def known(data: bytes, case, work: Path) -> bool:
        return is_issue_12(data, mutate(data, case))

    return Target(name, seed, cases, check, known)


PLY_TYPES = ["float", "double", "uchar", "char", "short", "ushort", "int", "uint", "int8", "float32", "bogus"]
PLY_LINES = st.one_of(
    st.tuples(st.just("element vertex"), st.sampled_from([0, 1, 599, 601, 2**31, 10**12, -1]).map(str)),
    st.tuples(st.just("element face"), st.integers(0, 5).map(str)),
    st.tuples(
        st.sampled_from(PLY_TYPES).map(lambda t: f"property {t}"), st.sampled_from(["x", "y", "z", "red", "w", ""])
    ),
    st.tuples(st.just("property list uchar int"), st.sampled_from(["x", "vertex_indices"])),
    st.tuples(
        st.just("format"), st.sampled_from(["ascii 1.0", "binary_big_endian 1.0", "binary_little_endian 2.0", "x"])
    ),
    st.tuples(st.just("comment"), st.text(max_size=12)),
    st.tuples(st.text(max_size=12), st.text(max_size=12)),
)


def _ply_target(name: str, text: bool) -> Target:
    def seed(d: Path) -> bytes:
        return write_ply_seed(d / "in.ply", text=text)

    def cases(data: bytes) -> st.SearchStrategy:
        n_lines = data[: data.index(b"end_header\n")].count(b"\n") + 1
        line_ops = st.one_of(
            st.tuples(st.just("replace"), st.integers(1, n_lines - 1), PLY_LINES.map(" ".join)),
            st.tuples(st.just("delete"), st.integers(1, n_lines), st.just("")),
            st.tuples(st.just("insert"), st.integers(1, n_lines), PLY_LINES.map(" ".join)),
        )
        return st.tuples(st.lists(line_ops, max_size=3), st.lists(BYTE_OPS, max_size=3)).filter(lambda c: any(c))

    def check(data: bytes, case, work: Path) -> str:
        line_ops, byte_ops = case
        end = data.index(b"end_header\n") + len(b"end_header\n")
        lines = data[:end].decode("ascii").split("\n")[:-1]
        for op, at, line in line_ops:
            at = min(at, len(lines))
            if op == "replace" and at < len(lines):
                lines[at] = line
            elif op == "delete" and at < len(lines):
                del lines[at]
            elif op == "insert":
                lines.insert(at, line)
        body = apply_bytes(data[end:], byte_ops)
        (work / "in.ply").write_bytes("\n".join(lines).encode("utf-8", "replace") + b"\n" + body)
        return check_build(work / "in.ply", work)

    return Target(name, seed, cases, check)


NUMBER = st.one_of(
    st.floats(-1e6, 1e6, allow_nan=False).map(repr),
    st.integers(-(10**6), 10**6).map(str),
    st.sampled_from(["nan", "inf", "-inf", "1e999", "1,5", "0x10", "", "-", "1e", "+", "１", "3.", ".5", "1_000"]),
)
HEADER_NAMES = ["x", "y", "z", "X", "Y", "Z", "intensity", "i", "red", "r", "g", "b", "classification", "foo", ""]
COLUMNS = [None, "x,y,z", "x,y,z,_,intensity", "x=0,y=1,z=2,red=3", "z,y,x", "x,y", "x=9,y=1,z=2", "x,x,z", "y=1"]
SCALES = [None, "0.001", "1e-12", "1e6", "0", "-1", "nan"]


@st.composite
def text_files(draw) -> tuple[str, str, tuple[str, ...]]:
    """(file name, text, extra build options): numeric rows with a few odd lines among them."""
    ncols = draw(st.integers(1, 8))
    good = st.lists(st.floats(-1e5, 1e5, allow_nan=False).map(lambda v: f"{v:.3f}"), min_size=ncols, max_size=ncols)
    rows = draw(st.lists(good, min_size=0, max_size=30))
    for _ in range(draw(st.integers(0, 3))):
        rows.insert(draw(st.integers(0, len(rows))), draw(st.lists(NUMBER, max_size=9)))
    delim = draw(st.sampled_from([",", ";", "\t", " ", "  ", " , "]))
    lines = [delim.join(r) for r in rows]
    if draw(st.booleans()):
        lines.insert(0, delim.join(draw(st.lists(st.sampled_from(HEADER_NAMES), min_size=1, max_size=ncols + 1))))
    if draw(st.booleans()):
        lines.insert(0, draw(st.sampled_from(["# scan", "// export", "", str(len(rows)), "-3", "999999999999"])))
    extra: tuple[str, ...] = ()
    if (cols := draw(st.sampled_from(COLUMNS))) is not None:
        extra += ("--columns", cols)
    if (scale := draw(st.sampled_from(SCALES))) is not None:
        extra += ("--scale", scale)
    name = "in" + draw(st.sampled_from([".xyz", ".txt", ".csv", ".pts"]))
    return name, "\n".join(lines) + draw(st.sampled_from(["\n", "", "\r\n"])), extra


def _text_target() -> Target:
    def check(_seed, case, work: Path) -> str:
        name, text, extra = case
        (work / name).write_text(text)
        return check_build(work / name, work, extra)

    return Target("text", lambda d: None, lambda _s: text_files(), check)


META_KEYS = [
    "name",
    "point_count",
    "node_count",
    "depth",
    "offset",
    "scale",
    "bbox_min",
    "bbox_max",
    "attributes",
    "crs_wkt",
    "point_files",
    "rgb_bits",
    "format",
    "format_version",
    "build",
]
JSON_VALUES = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(-(2**63), 2**63), st.floats(allow_nan=False), st.text(max_size=8)),
    lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=6), inner, max_size=3)),
    max_leaves=6,
)
DATASET_FILES = ["meta.json", "hierarchy.arrow", "points/top.arrow", "points/b0000.arrow"]
HIERARCHY_INTS = st.one_of(
    st.sampled_from([-2, -1, 0, 1, 2, 3, 50, 2**31 - 1, -(2**31)]), st.integers(-(2**31), 2**31 - 1)
)
HIERARCHY_FLOATS = st.one_of(st.sampled_from([math.nan, math.inf, -math.inf, 0.0, 1e300]), st.floats())


def _hierarchy_ops():
    from protocol.dataset import HIERARCHY_SCHEMA

    cols = [(f.name, "f" if str(f.type).startswith("double") else "i") for f in HIERARCHY_SCHEMA]
    return st.sampled_from(cols).flatmap(
        lambda c: st.tuples(
            st.just("cell"), st.just(c[0]), st.integers(0, 1 << 16), HIERARCHY_FLOATS if c[1] == "f" else HIERARCHY_INTS
        )
    )


def dataset_ops():
    return st.one_of(
        st.tuples(st.just("bytes"), st.sampled_from(DATASET_FILES), st.lists(BYTE_OPS, min_size=1, max_size=3)),
        st.tuples(st.just("meta"), st.sampled_from(META_KEYS), JSON_VALUES),
        st.tuples(st.just("meta-drop"), st.sampled_from(META_KEYS), st.none()),
        _hierarchy_ops(),
        st.tuples(st.just("rows"), st.integers(0, 1 << 16), st.none()),
    )


def apply_dataset_op(ds: Path, op) -> None:
    """One damage; a structured one on a file an earlier op left unparseable is skipped (the
    earlier damage stands)."""
    import pyarrow as pa

    kind = op[0]
    if kind == "bytes":
        p = ds / op[1]
        p.write_bytes(apply_bytes(p.read_bytes(), op[2]))
        return
    if kind in ("meta", "meta-drop"):
        try:
            meta = json.loads((ds / "meta.json").read_bytes())
        except ValueError:
            return
        if not isinstance(meta, dict):
            return
        if kind == "meta":
            meta[op[1]] = op[2]
        else:
            meta.pop(op[1], None)
        (ds / "meta.json").write_text(json.dumps(meta))
        return
    try:
        with pa.OSFile(str(ds / "hierarchy.arrow")) as f:
            table = pa.ipc.open_file(f).read_all()
        if kind == "rows":
            table = table.slice(0, op[1] % (table.num_rows + 1))
        elif table.num_rows:
            _, col, row, value = op
            i = table.schema.get_field_index(col)
            values = table.column(i).to_pylist()
            values[row % len(values)] = value
            table = table.set_column(i, table.schema.field(i), pa.array(values, table.schema.field(i).type))
    except (OSError, pa.ArrowException, KeyError, ValueError, OverflowError):
        return  # unparseable, or a value the column's type cannot hold
    with pa.OSFile(str(ds / "hierarchy.arrow"), "wb") as sink, pa.ipc.new_file(sink, table.schema) as w:
        w.write_table(table)


def _dataset_target() -> Target:
    def seed(d: Path) -> Path:
        write_las_seed(d / "seed.las", n=3000)
        out = d / "seed.pcvr"
        rc, _, err = pcvr(["build", str(d / "seed.las"), "-o", str(out), "-q", "--leaf-size", "200"], 300)
        assert rc == 0, err
        return out

    def check(seed_ds: Path, ops, work: Path) -> str:
        ds = work / "damaged.pcvr"
        shutil.copytree(seed_ds, ds)
        for op in ops:
            apply_dataset_op(ds, op)
        return check_dataset(ds)

    return Target("dataset", seed, lambda _s: st.lists(dataset_ops(), min_size=1, max_size=3), check)


def write_e57_seed(path: Path) -> bytes:
    """A small real E57 (pye57): two scans, one with intensity and colour, one posed."""
    import pye57

    xyz = _xyz(800, 2) / 1000.0
    e = pye57.E57(str(path), mode="w")
    try:
        first = {"cartesianX": xyz[:500, 0], "cartesianY": xyz[:500, 1], "cartesianZ": xyz[:500, 2]}
        first["intensity"] = np.linspace(0.0, 1.0, 500, dtype=np.float32)
        rgb = (np.arange(1500) % 256).astype(np.uint8).reshape(500, 3)
        first.update(colorRed=rgb[:, 0].copy(), colorGreen=rgb[:, 1].copy(), colorBlue=rgb[:, 2].copy())
        e.write_scan_raw(first)
        second = {"cartesianX": xyz[500:, 0], "cartesianY": xyz[500:, 1], "cartesianZ": xyz[500:, 2]}
        e.write_scan_raw(
            second, rotation=np.array([0.9238795, 0.0, 0.0, 0.3826834]), translation=np.array([5.0, 5.0, 0.0])
        )
    finally:
        e.close()
    return path.read_bytes()


def check_build_file(inp: str, work: str) -> str:
    """:func:`check_build` with plain strings (what :mod:`bench.isolated` passes to its child)."""
    return check_build(Path(inp), Path(work))


_child = None


def isolated_child():
    """The reusable child process the E57 cases run in (started on first use)."""
    global _child
    if _child is None:
        from bench.isolated import Child

        _child = Child()
    return _child


def _e57_target() -> Target:
    """E57 through a child process (pye57 is C++: a crash there must not end the fuzzer), with
    structure-aware mutations (bench/e57_mutations.py): most keep the page checksums good, so the
    damage reaches the header checks, the XML parser and the point reader."""
    from bench import e57_mutations as E

    u32 = st.one_of(st.sampled_from([0, 1, 2, 3, 2**31, 2**32 - 1]), st.integers(0, 2**32 - 1))

    def u64(near: int):
        marks = [0, 1, 47, 48, 1020, 1023, 1024, 1025, 2**31 - 1, 2**32, 2**63 - 1, 2**64 - 1]
        marks += [max(0, near + d) for d in (-1024, -1021, -1, 1, 4, 1024)]
        return st.one_of(st.sampled_from(marks), st.integers(0, 2**64 - 1))

    def cases(data: bytes) -> st.SearchStrategy:
        h = E.header(data)
        header_op = st.one_of(
            *(
                st.tuples(st.just("header"), st.tuples(st.just(k), u32 if k in ("major", "minor") else u64(h[k])))
                for k in sorted(E.HEADER_FIELDS)
            )
        )
        xml_op = st.one_of(
            st.tuples(st.just("value"), st.integers(0, 10**4), st.sampled_from(E.XML_VALUES)),
            st.tuples(st.just("type"), st.integers(0, 10**4), st.sampled_from(E.XML_TYPES)),
            st.tuples(st.just("drop"), st.integers(0, 10**4), st.just("")),
        )
        op = st.one_of(
            header_op,
            st.tuples(st.just("xml"), xml_op),
            st.tuples(st.just("xml"), xml_op),  # twice as likely: the XML drives the reader
            st.tuples(st.just("xml-bytes"), st.lists(BYTE_OPS, min_size=1, max_size=2)),
            st.tuples(st.just("binary"), st.lists(BYTE_OPS, min_size=1, max_size=3)),
            st.tuples(
                st.just("section"),
                st.tuples(
                    st.integers(0, 1),
                    st.sampled_from(sorted(E.SECTION_FIELDS)),
                    st.one_of(
                        st.sampled_from([0, 1, 2, 3, 5, 6, 255, 1020, 1024, 65535, 2**63, 2**64 - 1]),
                        st.integers(0, 2**64 - 1),
                    ),
                ),
            ),
            st.tuples(
                st.just("section"),
                st.tuples(st.integers(0, 1), st.sampled_from(sorted(E.SECTION_FIELDS)), st.integers(0, 300)),
            ),
            st.tuples(st.just("raw"), st.lists(BYTE_OPS, min_size=1, max_size=2)),
        )
        return st.lists(op, min_size=1, max_size=3)

    def check(data: bytes, ops, work: Path) -> str:
        (work / "in.e57").write_bytes(E.mutate(data, ops, apply_bytes))
        return isolated_child().call(
            "bench.fuzz", "check_build_file", (str(work / "in.e57"), str(work)), timeout_s=2 * CASE_SECONDS + 20
        )

    return Target("e57", lambda d: write_e57_seed(d / "in.e57"), cases, check)


TARGETS = {
    t.name: t
    for t in (
        _las_target("las", "in.las", 3, "1.2"),
        _las_target("las14", "in.las", 6, "1.4"),
        _las_target("laz", "in.laz", 3, "1.2"),
        _ply_target("ply", text=False),
        _ply_target("ply-ascii", text=True),
        _text_target(),
        _dataset_target(),
        _e57_target(),
    )
}


# -- running ------------------------------------------------------------------------------------
@dataclass
class Tally:
    tried: int = 0
    outcomes: dict = field(default_factory=dict)
    known: int = 0  # defects on issue 12's headers
    defects: dict = field(default_factory=dict)  # signature -> (message, minimal case)


def run_case(target: Target, seed, case, root: Path) -> str:
    """One case in a fresh directory under ``root`` (removed after)."""
    work = Path(tempfile.mkdtemp(prefix="case-", dir=root))
    try:
        return target.check(seed, case, work)
    finally:
        shutil.rmtree(work, ignore_errors=True)


def explore(target: Target, seed, root: Path, tally: Tally, *, examples: int, derandomize: bool) -> None:
    """One hypothesis run of ``examples`` cases; a new defect is recorded with its case, a known
    one (recorded earlier, or issue 12's) is counted and passed."""

    @settings(
        max_examples=examples,
        deadline=None,
        database=None,
        derandomize=derandomize,
        phases=(Phase.explicit, Phase.generate),  # no shrinking: a hang would cost its bound per try
        suppress_health_check=list(HealthCheck),
        print_blob=False,
    )
    @given(case=target.cases(seed))
    def prop(case):
        tally.tried += 1
        try:
            outcome = run_case(target, seed, case, root)
        except Defect as d:
            if d.signature in tally.defects:
                return
            if target.known(seed, case, root):
                tally.known += 1
                return
            raise
        tally.outcomes[outcome] = tally.outcomes.get(outcome, 0) + 1

    try:
        prop()
    except Exception as exc:  # a Defect, or several (hypothesis groups distinct failures)
        for d in getattr(exc, "exceptions", (exc,)):
            notes = [n for n in getattr(d, "__notes__", []) if "case=" in n]
            sig = d.signature if isinstance(d, Defect) else f"harness {type(d).__name__}: {d}"[:120]
            tally.defects[sig] = (str(d) if isinstance(d, Defect) else sig, notes[-1] if notes else "")


def subprocess_case(inp: Path, out: Path, timeout_s: float = 60) -> tuple[int, str]:
    """``pcvr build`` as a child process: a crash (signal) or hang shows here as it would to a user."""
    proc = subprocess.run(
        [sys.executable, "-m", "services.launcher.cli", "build", str(inp), "-o", str(out), *BUILD_ARGS],
        capture_output=True,
        text=True,
        timeout=timeout_s,
    )
    return proc.returncode, proc.stderr


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--minutes", type=float, default=2.0, help="time to fuzz, shared evenly by the targets")
    p.add_argument("--targets", default=",".join(TARGETS), help="comma-separated targets: " + ", ".join(TARGETS))
    p.add_argument("--round", type=int, default=60, help="cases per hypothesis run (a new random seed each run)")


def main(args: argparse.Namespace) -> int:
    from services.loader.build import kernels

    names = [n.strip() for n in args.targets.split(",") if n.strip()]
    unknown = [n for n in names if n not in TARGETS]
    if unknown:
        print(f"pcvr bench fuzz: no target {unknown[0]!r} (have {', '.join(TARGETS)}).", file=sys.stderr)
        return 2
    kernels.warm_up()
    per_target = args.minutes * 60 / len(names)
    tallies: dict[str, Tally] = {}
    with tempfile.TemporaryDirectory(prefix="pcvr-fuzz-") as tmp:
        root = Path(tmp)
        for name in names:
            target, tally = TARGETS[name], Tally()
            seed_dir = root / f"seed-{name}"
            seed_dir.mkdir()
            seed = target.seed(seed_dir)
            end = time.monotonic() + per_target
            while time.monotonic() < end:
                explore(target, seed, root, tally, examples=args.round, derandomize=False)
            tallies[name] = tally
            print(f"{name}: {tally.tried} cases, {len(tally.defects)} defect(s)", file=sys.stderr, flush=True)
    print(f"\npcvr bench fuzz: {args.minutes:g} min over {len(names)} targets")
    print(f"{'target':<10} {'cases':>7} {'built/sound':>12} {'refused':>8} {'problems':>9} {'known':>6} {'defects':>8}")
    for name, t in tallies.items():
        o = t.outcomes
        print(
            f"{name:<10} {t.tried:>7} {o.get('built', 0) + o.get('sound', 0):>12} {o.get('refused', 0):>8} "
            f"{o.get('problems', 0):>9} {t.known:>6} {len(t.defects):>8}"
        )
    for name, t in tallies.items():
        for message, example in t.defects.values():
            print(f"\nDEFECT [{name}] {message}\n  {example}")
    total = sum(len(t.defects) for t in tallies.values())
    print(f"\n{sum(t.tried for t in tallies.values())} cases, {total} defect(s)")
    return 0
