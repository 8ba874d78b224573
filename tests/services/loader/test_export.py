"""`pcvr export`: exact round trips of the real samples, boxes, LoD levels, atomic writes."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import laspy
import numpy as np
import pytest

from protocol.dataset import open_dataset
from services.loader.build import build_dataset
from services.loader.export import export
from services.runtime.errors import UserError

from .float_fixtures import cloud, write_ply

DATA = Path(__file__).parents[3] / "data"
SAMPLES = ["autzen_trim.laz", "simple.copc.laz"]
PCVR = str(Path(sys.executable).with_name("pcvr"))


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    out = {}
    d = tmp_path_factory.mktemp("datasets")
    for name, leaf in zip(SAMPLES, (4000, 100)):
        out[name] = d / f"{name.split('.')[0]}.pcvr"
        build_dataset([str(DATA / name)], str(out[name]), leaf_size=leaf)
    return out


def _crs(header) -> list[tuple]:
    return sorted(
        (
            v.user_id.rstrip("\0"),
            v.record_id,
            bytes(v.record_data_bytes()) if hasattr(v, "record_data_bytes") else bytes(v.record_data),
        )
        for v in header.vlrs
        if v.user_id.startswith("LASF_Proj")
    )


@pytest.mark.parametrize("name", SAMPLES)
@pytest.mark.parametrize("ext", [".las", ".laz"])
def test_full_export_reproduces_every_record(tmp_path, built, name, ext):
    with open_dataset(built[name]) as ds:
        assert len(ds.nodes) > 3  # the round trip crosses many nodes
    out = tmp_path / f"out{ext}"
    report = export(str(built[name]), str(out))
    a, b = laspy.read(str(DATA / name)), laspy.read(str(out))
    assert report["points"] == len(a.points) == len(b.points)
    assert b.header.point_format.id == a.header.point_format.id
    assert str(b.header.version) == str(a.header.version)
    assert np.array_equal(b.header.scales, a.header.scales) and np.array_equal(b.header.offsets, a.header.offsets)
    assert a.points.array.dtype == b.points.array.dtype
    assert np.array_equal(np.sort(a.points.array), np.sort(b.points.array))
    assert np.allclose(b.header.mins, a.header.mins) and np.allclose(b.header.maxs, a.header.maxs)
    assert _crs(b.header) == _crs(a.header) and _crs(a.header)
    assert b.header.global_encoding.wkt == a.header.global_encoding.wkt
    assert [p.name for p in tmp_path.iterdir()] == [out.name]  # no temporary left


def test_bbox_export_equals_a_brute_force_filter(tmp_path, built):
    a = laspy.read(str(DATA / "autzen_trim.laz"))
    x, y, z = np.asarray(a.x), np.asarray(a.y), np.asarray(a.z)
    box = [636300.0, 849050.0, 636700.0, 849300.0]
    report = export(str(built["autzen_trim.laz"]), str(tmp_path / "box.las"), bbox=box)
    b = laspy.read(str(tmp_path / "box.las"))
    keep = (x >= box[0]) & (x <= box[2]) & (y >= box[1]) & (y <= box[3])
    assert 0 < keep.sum() < len(keep) // 2
    assert np.array_equal(np.sort(a.points.array[keep]), np.sort(b.points.array))
    with open_dataset(built["autzen_trim.laz"]) as ds:
        assert report["nodes"] < len(ds.nodes)  # node boxes pruned whole subtrees
    box6 = box + [420.0, 440.0]
    export(str(built["autzen_trim.laz"]), str(tmp_path / "box6.las"), bbox=box6)
    keep6 = keep & (z >= 420.0) & (z <= 440.0)
    assert len(laspy.read(str(tmp_path / "box6.las")).points) == keep6.sum() > 0


def test_level_export_is_the_lod_down_to_that_depth(tmp_path, built):
    path = built["autzen_trim.laz"]
    with open_dataset(path) as ds:
        want = [int(ds.nodes.own_count[ds.nodes.depth <= lv].sum()) for lv in (0, 1, 2)]
        depth = ds.meta.depth
    got = [export(str(path), str(tmp_path / f"l{lv}.las"), level=lv)["points"] for lv in (0, 1, 2)]
    assert got == want and want[0] < want[1] < want[2]
    assert export(str(path), str(tmp_path / "all.las"), level=depth)["points"] == 110_000


def test_empty_selection_and_bad_options_write_nothing(tmp_path, built):
    path = str(built["autzen_trim.laz"])
    with pytest.raises(UserError, match="no points in the selection"):
        export(path, str(tmp_path / "e.las"), bbox=[0, 0, 1, 1])
    with pytest.raises(UserError, match="must end in .las or .laz"):
        export(path, str(tmp_path / "e.ply"))
    with pytest.raises(UserError, match="--bbox takes 4"):
        export(path, str(tmp_path / "e.las"), bbox=[1, 2, 3])
    assert list(tmp_path.iterdir()) == []


def test_float_source_dataset_exports_as_las14(tmp_path):
    v = cloud(2000)
    write_ply(tmp_path / "c.ply", v)
    build_dataset([str(tmp_path / "c.ply")], str(tmp_path / "c.pcvr"), leaf_size=500)
    export(str(tmp_path / "c.pcvr"), str(tmp_path / "c.las"))
    las = laspy.read(str(tmp_path / "c.las"))
    assert las.header.point_format.id == 7 and str(las.header.version) == "1.4"
    assert "quality" in list(las.point_format.extra_dimension_names)
    # sort both by quantized position (points 1 mm apart collide), intensity breaks ties
    order = np.lexsort([np.asarray(las.intensity)] + [np.rint(np.asarray(las[c]) * 1000) for c in "zyx"])
    ref = np.lexsort([v["intensity"]] + [np.rint(v[c] * 1000) for c in "zyx"])
    assert np.abs(np.asarray(las.x)[order] - v["x"][ref]).max() <= 0.0005 + 1e-9
    assert np.array_equal(np.asarray(las.red)[order], v["red"][ref].astype(np.uint16) * 257)  # 8 -> 16 bit
    assert np.array_equal(np.asarray(las.classification)[order], v["classification"][ref])


def test_cli(tmp_path, built):
    r = subprocess.run(
        [PCVR, "export", str(built["simple.copc.laz"]), "-o", str(tmp_path / "s.laz"), "--level", "1"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    assert "wrote" in r.stdout and (tmp_path / "s.laz").exists()
    r = subprocess.run(
        [PCVR, "export", str(tmp_path / "missing.pcvr"), "-o", str(tmp_path / "m.las")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


_CHILD = """
import sys
from services.loader.export import export
export(sys.argv[1], sys.argv[2], level=int(sys.argv[3]) if len(sys.argv) > 3 else None)
print([l for l in open('/proc/self/status') if l.startswith('VmHWM')][0].split()[1])
"""


def test_export_memory_does_not_grow_with_the_dataset(tmp_path):
    from services.loader.synth import synthesize

    synthesize(str(tmp_path / "s.las"), 1_500_000, seed=5)
    build_dataset([str(tmp_path / "s.las")], str(tmp_path / "s.pcvr"), leaf_size=20_000)

    def peak_kib(*args) -> int:
        r = subprocess.run(
            [sys.executable, "-c", _CHILD, str(tmp_path / "s.pcvr"), *args],
            capture_output=True,
            text=True,
            timeout=300,
            cwd=Path(__file__).parents[3],
        )
        assert r.returncode == 0, r.stderr
        return int(r.stdout.strip())

    small = peak_kib(str(tmp_path / "root.las"), "0")  # the root node only
    full = peak_kib(str(tmp_path / "all.las"))  # 51 MB of records, 1.5M points
    assert len(laspy.read(str(tmp_path / "all.las")).points) == 1_500_000
    assert full < small + 30 * 1024, (small, full)  # holding the records alone: 51 MB
