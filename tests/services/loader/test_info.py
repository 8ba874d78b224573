"""`pcvr info` summaries and `--check` catching tampered datasets."""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

from protocol.crs import epsg_of
from protocol.dataset import HIERARCHY_FILE, META_FILE, open_dataset
from services.loader.build import build_dataset
from services.loader.info import check, summarize
from services.loader.synth import WKT_32632, synthesize

from .las_fixtures import write_las

DATA = Path(__file__).parents[3] / "data"
PCVR = str(Path(sys.executable).with_name("pcvr"))


@pytest.fixture(scope="module")
def autzen(tmp_path_factory):
    path = tmp_path_factory.mktemp("info") / "autzen.pcvr"
    build_dataset([str(DATA / "autzen_trim.laz")], str(path), leaf_size=4000)
    return path


@pytest.fixture
def copy(autzen, tmp_path):
    dst = tmp_path / "copy.pcvr"
    shutil.copytree(autzen, dst)
    return dst


def _tamper(path: Path, **changes) -> None:
    """Rewrite hierarchy.arrow with some NodeTable columns replaced (a hand-edited dataset)."""
    with open_dataset(path) as ds:
        nodes = ds.nodes
        cols = {k: np.array(getattr(nodes, k), copy=True) for k in changes}
    for k, f in changes.items():
        f(cols[k])
    table = dataclasses.replace(nodes, **cols).to_arrow()
    with pa.OSFile(str(path / HIERARCHY_FILE), "wb") as sink, pa.ipc.new_file(sink, table.schema) as w:
        w.write_table(table)


def _inner(path: Path) -> int:
    with open_dataset(path) as ds:
        return int(np.flatnonzero(~ds.nodes.is_leaf)[1])


def test_summary(autzen):
    s = summarize(str(autzen))
    assert s["points"] == 110_000 and s["nodes"] > 3 and s["leaves"] == (s["nodes"] + 1) // 2
    assert 0 < s["leaf_points"]["min"] <= s["leaf_points"]["mean"] <= s["leaf_points"]["max"] <= 4000
    assert s["crs"]["name"] == "NAD_1983_HARN_Lambert_Conformal_Conic" and s["crs"]["epsg"] is None
    assert s["source_format"] == "LAZ 1.2 point format 3" and s["las_point_format"] == 3
    assert {"intensity", "classification", "gps_time", "red"} <= {a["name"] for a in s["attributes"]}
    assert s["size_bytes"] > 100_000 and s["build"]["leaf_size"] == 4000 and s["crs_vlrs"] >= 1
    assert np.allclose(s["bbox_min"], [636001.76, 848935.2, 406.26])


def test_epsg_from_wkt_and_geokeys(tmp_path):
    assert epsg_of(WKT_32632, None) == 32632  # the outermost authority, not the datum's
    assert epsg_of('GEOGCS["x",DATUM["d",AUTHORITY["EPSG","6326"]]]', None) is None
    assert epsg_of(None, (1, 1, 0, 2, 1024, 0, 1, 1, 3072, 0, 1, 2992)) == 2992
    synthesize(str(tmp_path / "s.las"), 20_000, seed=1)
    build_dataset([str(tmp_path / "s.las")], str(tmp_path / "s.pcvr"), leaf_size=5000)
    r = subprocess.run([PCVR, "info", str(tmp_path / "s.pcvr")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "EPSG:32632 -- WGS 84 / UTM zone 32N" in r.stdout and "20,000" in r.stdout


def test_fresh_dataset_checks_ok(autzen):
    problems, _notes = check(str(autzen))
    assert problems == []
    r = subprocess.run([PCVR, "info", "--check", str(autzen)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip().splitlines()[-1].startswith("OK: ")
    r = subprocess.run([PCVR, "info", "--check", "--json", str(autzen)], capture_output=True, text=True, timeout=120)
    doc = json.loads(r.stdout)
    assert doc["check"]["ok"] is True and doc["points"] == 110_000


@pytest.mark.parametrize(
    "what,pattern",
    [
        ("subtree", r"node 0 has subtree_count .* but own \+ children"),
        ("own", r"node \d+ has \d[\d,]* points but own_count"),
        ("split", r"splits axis [xyz] at .* but its (lower|upper) child"),
        ("bbox", r"node \d+ has points outside its box"),
        ("parent", r"names 0 as its parent"),
    ],
)
def test_check_catches_a_tampered_hierarchy(copy, what, pattern):
    inner = _inner(copy)
    if what == "subtree":
        _tamper(copy, subtree_count=lambda a: a.__setitem__(0, a[0] + 5))
    elif what == "own":
        leaf = int(np.flatnonzero(open_dataset(copy).nodes.is_leaf)[0])
        _tamper(copy, own_count=lambda a: a.__setitem__(leaf, a[leaf] - 1))
    elif what == "split":
        with open_dataset(copy) as ds:
            axis, lo = int(ds.nodes.split_axis[inner]), int(ds.nodes.child_lo[inner])
            mid = (ds.nodes.bbox_min[lo, axis] + ds.nodes.bbox_max[lo, axis]) / 2
        _tamper(copy, split_value=lambda a: a.__setitem__(inner, mid))
    elif what == "bbox":
        _tamper(copy, bbox_max=lambda a: a.__setitem__(inner, a[inner] - 50.0))
    elif what == "parent":
        _tamper(copy, parent=lambda a: a.__setitem__(int(open_dataset(copy).nodes.child_lo[inner]), 0))
    problems, _ = check(str(copy))
    assert problems and any(__import__("re").search(pattern, p) for p in problems), problems
    r = subprocess.run(
        [sys.executable, "-m", "services.launcher.cli", "info", "--check", str(copy)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=Path(__file__).resolve().parents[3],
    )
    assert r.returncode == 1 and "Traceback" not in r.stderr
    out = [ln for ln in r.stdout.splitlines() if not ln.startswith("note: ")]
    assert out and all(ln.endswith(".") for ln in out) and not any(ln.startswith("OK") for ln in out)


def test_check_catches_meta_and_point_file_damage(copy):
    meta = json.loads((copy / META_FILE).read_text())
    meta["point_count"] += 1
    meta["attributes"][0]["dtype"] = "float32"  # intensity is uint16 in the point files
    (copy / META_FILE).write_text(json.dumps(meta))
    problems, _ = check(str(copy))
    assert "meta.json says 110,001 points but the nodes hold 110,000." in problems
    assert "column 'intensity' is uint16 in the point files but float32 in meta.json." in problems
    victim = copy / meta["point_files"][-1]
    victim.write_bytes(victim.read_bytes()[:200])  # a truncated point file costs its nodes: a problem, named
    r = subprocess.run([PCVR, "info", "--check", str(copy)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 1 and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    assert victim.name in r.stdout, r.stdout


def _duplicated_grid(tmp_path, offset: float) -> Path:
    """Many points per grid value, so medians fall on runs of equal coordinates: a split value
    equals the largest coordinate of its lower child, as the same float."""
    xyz = np.random.default_rng(0).integers(0, 40, (20_000, 3))
    src = write_las(tmp_path / f"dup{offset:g}.las", xyz, scale=(0.001,) * 3, offset=(offset, offset, offset / 100))
    out = tmp_path / f"dup{offset:g}.pcvr"
    build_dataset([str(src)], str(out), leaf_size=500)
    return out


@pytest.mark.parametrize("offset", [0.0, 1e5, 1e6, 1e7, 1e8])
def test_a_correct_dataset_far_from_the_origin_checks_ok(tmp_path, offset):
    problems, _ = check(str(_duplicated_grid(tmp_path, offset)))
    assert problems == []


def test_problems_are_counted_in_full_and_written_as_plain_numbers(tmp_path):
    path = _duplicated_grid(tmp_path, 1e8)
    with open_dataset(path) as ds:
        inner = np.flatnonzero(~ds.nodes.is_leaf)
        lo = ds.nodes.child_lo[inner]
        axis = ds.nodes.split_axis[inner]
        below = ds.nodes.bbox_min[lo, axis] - 1.0  # every lower child now reaches past its split
    assert len(inner) > 10

    def move(a):
        a[inner] = below

    _tamper(path, split_value=move)
    r = subprocess.run([PCVR, "info", "--check", str(path)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 1, r.stderr
    lines = r.stdout.strip().splitlines()
    assert f"... and {len(inner) - 10:,} more problems of the kind 'split'." in lines
    assert r.stderr.strip() == f"pcvr info: {path} has {len(inner):,} problems."
    assert "np." not in r.stdout and "float64" not in r.stdout
    first = __import__("re").search(r"splits axis [xyz] at (\S+) but its lower child \d+ reaches (\S+)\.$", lines[0])
    assert first and float(first.group(1)) < float(first.group(2)) and float(first.group(1)) > 1e6, lines[0]


def test_missing_dataset_is_one_line(tmp_path):
    r = subprocess.run([PCVR, "info", str(tmp_path / "none.pcvr")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stderr.strip() == f"pcvr info: {tmp_path / 'none.pcvr'}: no such dataset."


def test_check_names_a_truncated_point_file_and_its_nodes(copy):
    bucket = next(p for p in sorted((copy / "points").iterdir()) if p.name != "top.arrow")
    bucket.write_bytes(bucket.read_bytes()[:1000])
    with open_dataset(copy) as ds:
        lost = ds.damaged_nodes()
    r = subprocess.run(
        [sys.executable, "-m", "services.launcher.cli", "info", "--check", str(copy)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=Path(__file__).resolve().parents[3],
    )
    assert r.returncode == 1 and "Traceback" not in r.stderr
    line = next(x for x in r.stdout.splitlines() if str(bucket) in x)
    assert "is not a whole Arrow file" in line and f"{len(lost):,} node(s) lost ({lost[0]}-{lost[-1]})" in line
