"""The kd-tree builder on real files: exact round trip, additivity, balance, coverage, limits."""

from __future__ import annotations

import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import laspy
import numpy as np
import pytest

from protocol.dataset import open_dataset
from services.loader.build import build_dataset, kernels
from services.loader.build.progress import Progress
from services.runtime.errors import UserError

from .las_fixtures import terrain_xyz, write_las

DATA = Path(__file__).resolve().parents[3] / "data"
PCVR = str(Path(sys.executable).with_name("pcvr"))


def las_columns(path) -> dict[str, np.ndarray]:
    las = laspy.read(str(path))
    rec = las.points
    return {d: np.asarray(rec[d]) for d in rec.point_format.dimension_names}


def dataset_columns(path) -> dict[str, np.ndarray]:
    with open_dataset(path) as ds:
        batches = [b for _, b in ds.iter_nodes()]
        return {name: np.concatenate([b.column(name).to_numpy() for b in batches]) for name in ds.schema.names}


def sorted_rows(cols: dict[str, np.ndarray], names) -> np.ndarray:
    keys = [cols[n] for n in reversed(names)]
    order = np.lexsort(keys)
    return np.stack([cols[n][order].astype(np.float64) for n in names], axis=1)


def assert_exact(las_path, ds_path):
    a, b = las_columns(las_path), dataset_columns(ds_path)
    names = list(a)
    assert set(names) == set(b), f"attributes differ: {set(names) ^ set(b)}"
    np.testing.assert_array_equal(sorted_rows(a, names), sorted_rows(b, names))


@pytest.mark.parametrize(
    "sample,limit", [("autzen_trim.laz", "1G"), ("vol_total.laz", "150M"), ("simple.copc.laz", "1G")]
)
def test_round_trip_is_exact_on_real_samples(tmp_path, sample, limit):
    out = tmp_path / "d.pcvr"
    rep = build_dataset([str(DATA / sample)], str(out), leaf_size=5000, memory_limit=limit)
    assert_exact(DATA / sample, out)
    with open_dataset(out) as ds:
        assert ds.meta.point_count == rep.points == laspy.open(str(DATA / sample)).header.point_count
        assert ds.meta.crs_wkt or ds.meta.crs_geotiff_keys, "the input's CRS must be kept"
    if sample == "vol_total.laz":
        assert rep.buckets > 1, "150M must force the out-of-core path on this sample"


def test_crs_and_scales_are_kept(tmp_path):
    out = tmp_path / "a.pcvr"
    build_dataset([str(DATA / "autzen_trim.laz")], str(out))
    src = laspy.open(str(DATA / "autzen_trim.laz")).header
    with open_dataset(out) as ds:
        assert "Lambert_Conformal_Conic" in ds.meta.crs_wkt
        assert ds.meta.scale == tuple(src.scales) and ds.meta.offset == tuple(src.offsets)
        assert ds.meta.las_point_format == 3 and ds.meta.rgb_bits == 8  # autzen: 8-bit values in 16-bit fields
        assert {r["record_id"] for r in ds.meta.build["crs_vlrs"]} >= {34735, 2112}


def check_structure(ds, leaf_size):
    n = ds.nodes
    leaf = n.is_leaf
    assert (n.own_count[leaf] <= leaf_size).all()
    for v in range(len(n)):
        kids = n.children(v)
        assert n.subtree_count[v] == n.own_count[v] + sum(n.subtree_count[c] for c in kids)
        for c in kids:
            assert n.parent[c] == v and n.depth[c] == n.depth[v] + 1
            assert (n.bbox_min[c] >= n.bbox_min[v] - 1e-9).all() and (n.bbox_max[c] <= n.bbox_max[v] + 1e-9).all()
        if not kids:
            continue
        assert n.own_count[v] > 0, "an inner node must hold a representative subset"
    total = n.subtree_count[0]
    assert n.depth.max() <= math.ceil(math.log2(max(total / leaf_size, 1))) + 1
    assert n.depth.max() >= math.floor(math.log2(max(total / leaf_size, 1))) - 1


def test_balanced_and_additive_on_a_skewed_cloud(tmp_path):
    # 90% of the points in a 1% corner: an octree would go deep there, the kd-tree stays balanced
    rng = np.random.default_rng(3)
    dense = rng.integers(0, 2000, (180_000, 3))
    sparse = rng.integers(0, 200_000, (20_000, 3))
    xyz = np.concatenate([dense, sparse])
    path = write_las(tmp_path / "skew.las", xyz)
    out = tmp_path / "s.pcvr"
    build_dataset([str(path)], str(out), leaf_size=4000, memory_limit="1G")
    with open_dataset(out) as ds:
        check_structure(ds, 4000)
        leaves = ds.nodes.depth[ds.nodes.is_leaf]
        assert leaves.max() - leaves.min() <= 1, "median splits keep every leaf at the same depth (within one)"
    assert_exact(path, out)


def test_out_of_core_matches_in_memory_structure(tmp_path):
    xyz = terrain_xyz(300_000, seed=5)
    path = write_las(tmp_path / "t.las", xyz)
    a, b = tmp_path / "mem.pcvr", tmp_path / "ooc.pcvr"
    ra = build_dataset([str(path)], str(a), leaf_size=5000, memory_limit="4G")
    rb = build_dataset([str(path)], str(b), leaf_size=5000, memory_limit="140M")
    assert ra.buckets == 1 and rb.buckets > 1
    with open_dataset(b) as ds:
        check_structure(ds, 5000)
    assert_exact(path, b)


def test_inner_nodes_cover_their_boxes(tmp_path):
    xyz = terrain_xyz(200_000, seed=9)
    path = write_las(tmp_path / "t.las", xyz)
    out = tmp_path / "t.pcvr"
    build_dataset([str(path)], str(out), leaf_size=4000)
    with open_dataset(out) as ds:
        n = ds.nodes
        for v in np.flatnonzero(~n.is_leaf):
            own = ds.node_xyz_world(v)[:, :2]
            # every 4x4 cell of the node's XY box that holds subtree points holds own points too
            lo, hi = n.bbox_min[v, :2], n.bbox_max[v, :2]
            sub = np.concatenate([ds.node_xyz_world(d)[:, :2] for d in _subtree(n, v)])
            cell = lambda p: np.minimum(((p - lo) / np.maximum(hi - lo, 1e-9) * 4).astype(int), 3)
            occupied = {tuple(c) for c in cell(sub)}
            covered = {tuple(c) for c in cell(own)}
            assert occupied <= covered, f"node {v}: sample misses cells {occupied - covered}"


def _subtree(n, v):
    out, stack = [], [v]
    while stack:
        u = stack.pop()
        out.append(u)
        stack.extend(n.children(u))
    return out


@pytest.mark.parametrize("case", ["one", "equal", "line", "plane", "cluster_10km", "utm_mm"])
def test_degenerate_inputs(tmp_path, case):
    rng = np.random.default_rng(1)
    scale, offset = (0.01, 0.01, 0.01), (0.0, 0.0, 0.0)
    if case == "one":
        xyz = np.array([[5, 6, 7]])
    elif case == "equal":
        xyz = np.tile([[100, 200, 300]], (30_000, 1))
    elif case == "line":
        t = rng.integers(0, 1_000_000, 30_000)
        xyz = np.stack([t, 2 * t, np.zeros_like(t)], axis=1)
    elif case == "plane":
        xyz = np.stack(
            [rng.integers(0, 100_000, 30_000), rng.integers(0, 100_000, 30_000), np.zeros(30_000, int)], axis=1
        )
    elif case == "cluster_10km":  # 29,000 points in a 1 m cube, 1,000 spread over a 10 km square beside it
        dense = np.stack([rng.integers(0, 100, 29_000) for _ in range(3)], axis=1)
        sparse = np.stack([rng.integers(1_000_000, 2_000_000, 1000) for _ in range(2)] + [np.zeros(1000, int)], axis=1)
        xyz = np.concatenate([dense, sparse])
    else:  # UTM northing near 1e7 m at 1 mm: offsets carry the magnitude, integers the millimetres
        scale, offset = (0.001, 0.001, 0.001), (600_000.0, 9_990_000.0, 0.0)
        xyz = np.stack(
            [rng.integers(0, 500_000, 30_000), rng.integers(0, 500_000, 30_000), rng.integers(0, 20_000, 30_000)],
            axis=1,
        )
    path = write_las(tmp_path / f"{case}.las", xyz, scale=scale, offset=offset)
    out = tmp_path / f"{case}.pcvr"
    build_dataset([str(path)], str(out), leaf_size=1000)
    assert_exact(path, out)
    with open_dataset(out) as ds:
        check_structure(ds, 1000)
        assert np.isfinite(ds.nodes.spacing).all() and (ds.nodes.spacing > 0).all()
        if case == "utm_mm":
            w = ds.node_xyz_world(0)
            q = np.rint((w - np.array(offset)) / 0.001)
            np.testing.assert_array_equal(q.astype(np.int64), ds.node_xyz_int(0))  # 1 mm survives float64


def test_tiles_make_one_cloud_and_shift_to_one_grid(tmp_path):
    a = write_las(tmp_path / "a.las", terrain_xyz(20_000, seed=1), offset=(1000.0, 0.0, 0.0))
    b = write_las(tmp_path / "b.las", terrain_xyz(20_000, seed=2), offset=(1002.5, 0.0, 0.0), seed=1)
    out = tmp_path / "ab.pcvr"
    build_dataset([str(a), str(b)], str(out), leaf_size=2000)
    with open_dataset(out) as ds:
        world = np.concatenate([ds.node_xyz_world(v) for v in range(len(ds.nodes))])
    expect = np.concatenate([laspy.read(str(p)).xyz for p in (a, b)])
    np.testing.assert_allclose(np.sort(world[:, 0]), np.sort(expect[:, 0]), atol=1e-9, rtol=0)


def test_bad_inputs_get_one_sentence(tmp_path):
    good = write_las(tmp_path / "g.las", terrain_xyz(1000))
    cases = {}
    cases["missing"] = ([str(tmp_path / "nope.las")], "no such file")
    (tmp_path / "x.foo").write_text("1 2 3\n")
    cases["unknown"] = ([str(tmp_path / "x.foo")], "unknown point cloud format")
    data = good.read_bytes()
    (tmp_path / "trunc.las").write_bytes(data[: len(data) - 3000])
    cases["truncated"] = ([str(tmp_path / "trunc.las")], "truncated")
    lz = (DATA / "autzen_trim.laz").read_bytes()
    (tmp_path / "trunc.laz").write_bytes(lz[: len(lz) // 2])
    cases["truncated_laz"] = ([str(tmp_path / "trunc.laz")], "")
    (tmp_path / "zero.las").write_bytes(b"")
    cases["empty_file"] = ([str(tmp_path / "zero.las")], "")
    zero = write_las(tmp_path / "zero_pts.las", np.zeros((0, 3), int))
    cases["zero_points"] = ([str(zero)], "zero points")
    other = write_las(tmp_path / "o.las", terrain_xyz(1000), scale=(0.001, 0.001, 0.001))
    cases["scale"] = ([str(good), str(other)], "scale")
    crs = write_las(tmp_path / "c.las", terrain_xyz(1000), wkt='PROJCS["x"]')
    cases["crs"] = ([str(good), str(crs)], "CRS")
    for name, (inputs, needle) in cases.items():
        out = tmp_path / f"{name}.pcvr"
        proc = subprocess.run([PCVR, "build", *inputs, "-o", str(out), "--quiet"], capture_output=True, text=True)
        assert proc.returncode == 2, (name, proc.stderr)
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in proc.stderr, (name, proc.stderr)
        assert needle.lower() in lines[0].lower(), (name, lines[0])
        assert not out.exists() and not list(tmp_path.glob(f".{name}.pcvr.partial-*")), name


def test_existing_dataset_is_replaced_only_with_force(tmp_path):
    src = write_las(tmp_path / "g.las", terrain_xyz(3000))
    out = tmp_path / "g.pcvr"
    build_dataset([str(src)], str(out))
    with pytest.raises(UserError, match="--force"):
        build_dataset([str(src)], str(out))
    build_dataset([str(src)], str(out), force=True, leaf_size=500)
    with open_dataset(out) as ds:
        assert len(ds.nodes) > 1


def _start_and_wait_for_spill(src, out):
    proc = subprocess.Popen([PCVR, "build", str(src), "-o", str(out), "--quiet", "--memory-limit", "150M"])
    deadline = time.time() + 60
    while time.time() < deadline:
        if any(p.stat().st_size > 0 for p in out.parent.glob(f".{out.name}.partial-*/_spill/f*-*.raw")):
            return proc
        time.sleep(0.02)
    proc.kill()
    raise AssertionError("the build never reached its spill phase")


def test_killed_build_leaves_nothing_that_looks_like_a_dataset(tmp_path):
    src = write_las(tmp_path / "big.las", terrain_xyz(6_000_000, seed=4))
    out = tmp_path / "big.pcvr"
    proc = _start_and_wait_for_spill(src, out)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(30) != 0
    assert not out.exists()
    assert not list(tmp_path.glob(".big.pcvr.partial-*")), "SIGTERM must clean the temporary tree"
    proc = _start_and_wait_for_spill(src, out)
    proc.kill()
    proc.wait(30)
    assert not out.exists()
    assert list(tmp_path.glob(".big.pcvr.partial-*")), "kill -9 leaves its hidden partial tree behind"
    assert not list(tmp_path.glob(".big.pcvr.partial-*/meta.json")), "which never looks like a dataset"
    build_dataset([str(write_las(tmp_path / "s.las", terrain_xyz(100)))], str(out))  # next build sweeps it
    assert not list(tmp_path.glob(".big.pcvr.partial-*"))


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_a_force_build_killed_while_replacing_leaves_nothing_the_next_build_keeps(tmp_path):
    src = write_las(tmp_path / "s.las", terrain_xyz(500))
    out = tmp_path / "d.pcvr"
    build_dataset([str(src)], str(out))
    previous = tmp_path / f".d.pcvr.old-{_dead_pid()}"  # killed after moving the old dataset aside
    shutil.copytree(out, previous)
    build_dataset([str(src)], str(out), force=True)
    assert not list(tmp_path.glob(".d.pcvr.old-*")), "the next build must sweep the old tree"
    assert open_dataset(out).meta.point_count == 500


def test_a_force_build_killed_between_its_renames_gets_the_old_dataset_back(tmp_path):
    src = write_las(tmp_path / "s.las", terrain_xyz(500))
    out = tmp_path / "d.pcvr"
    build_dataset([str(src)], str(out))
    os.rename(out, tmp_path / f".d.pcvr.old-{_dead_pid()}")  # out gone, the old one aside: the only copy
    with pytest.raises(UserError, match="already exists"):
        build_dataset([str(src)], str(out))  # put back first, so it is not replaced without --force
    assert open_dataset(out).meta.point_count == 500 and not list(tmp_path.glob(".d.pcvr.old-*"))


#: shared-library pages (numba's LLVM, pyarrow, numpy) a process faults in count in its RSS, more
#: of them when the page cache is hot; they are shared and reclaimable, not the build's memory
LIBRARY_PAGES_MB = 120


def _build_in_child(src, out, limit_mb):
    """(buckets, peak anonymous MB, peak RSS MB) of a build in a fresh process. VmHWM, not
    ru_maxrss: a child's ru_maxrss starts at the forking parent's size (pytest's)."""
    code = (
        "from services.loader.build import build_dataset; "
        f"r = build_dataset([{str(src)!r}], {str(out)!r}, memory_limit='{limit_mb}M'); "
        "print(r.buckets, r.peak_anon, r.peak_rss)"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        check=True,
        cwd=Path(__file__).resolve().parents[3],
    )
    buckets, anon, rss = (int(v) for v in proc.stdout.split())
    return buckets, anon / 2**20, rss / 2**20


def test_memory_limit_holds_on_an_input_larger_than_it(tmp_path):
    n = 4_000_000  # about 136 MB of LAS records, ~450 MB to build in memory
    src = write_las(tmp_path / "m.las", terrain_xyz(n, seed=7))
    out = tmp_path / "m.pcvr"
    limit_mb = 300
    kernels.warm_up()  # compile into numba's on-disk cache first: the limit is about the build, not the JIT
    buckets, anon_mb, rss_mb = _build_in_child(src, out, limit_mb)
    assert buckets > 1
    assert anon_mb <= limit_mb, f"peak memory {anon_mb:.0f} MB over the {limit_mb} MB limit"
    assert rss_mb <= limit_mb + LIBRARY_PAGES_MB, f"peak RSS {rss_mb:.0f} MB"
    with open_dataset(out) as ds:
        assert ds.meta.point_count == n


def test_nonfinite_points_are_dropped_with_a_count_or_refused_when_strict(tmp_path):
    rows = ["x,y,z,intensity"] + [f"{i * 0.5:.3f},{(i % 7) * 1.25:.3f},{i * 0.01:.3f},{i}" for i in range(3000)]
    rows[10] = "nan,1,2,3"
    rows[20] = "1,inf,2,3"
    path = tmp_path / "p.csv"
    path.write_text("\n".join(rows) + "\n")
    out = tmp_path / "p.pcvr"
    proc = subprocess.run([PCVR, "build", str(path), "-o", str(out), "--quiet"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "dropped 2 points" in proc.stderr
    with open_dataset(out) as ds:
        assert ds.meta.point_count == 2998 and ds.meta.build["dropped_nonfinite"] == 2
        assert ds.meta.scale == (0.001, 0.001, 0.001)
    proc = subprocess.run(
        [PCVR, "build", str(path), "-o", str(tmp_path / "s.pcvr"), "--strict", "--quiet"],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and str(path) in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "s.pcvr").exists()


def test_attributes_option_keeps_only_what_is_asked(tmp_path):
    out = tmp_path / "a.pcvr"
    proc = subprocess.run(
        [
            PCVR,
            "build",
            str(DATA / "autzen_trim.laz"),
            "-o",
            str(out),
            "--quiet",
            "--attributes",
            "classification,red,green,blue",
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    with open_dataset(out) as ds:
        assert ds.schema.names == ["X", "Y", "Z", "classification", "red", "green", "blue"]
        assert ds.meta.attribute_names == ("classification", "red", "green", "blue")
    proc = subprocess.run(
        [PCVR, "build", str(DATA / "autzen_trim.laz"), "-o", str(tmp_path / "b.pcvr"), "--attributes", "colour"],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2 and "'colour'" in proc.stderr


def test_progress_bar_reports_rate_and_eta(tmp_path):
    import io

    from services.loader.build.progress import Progress

    stream = io.StringIO()
    src = write_las(tmp_path / "g.las", terrain_xyz(50_000))
    build_dataset([str(src)], str(tmp_path / "g.pcvr"), progress=Progress(enabled=True, stream=stream))
    text = stream.getvalue()
    assert "M pts/s" in text and "ETA" in text and "100.0%" in text
    quiet = io.StringIO()
    build_dataset([str(src)], str(tmp_path / "h.pcvr"), progress=Progress(enabled=None, stream=quiet))
    assert quiet.getvalue() == "", "no bar when the stream is not a terminal"


@pytest.mark.parametrize(
    "fmt,version",
    [
        (0, "1.0"),
        (1, "1.1"),
        (2, "1.2"),
        (3, "1.2"),
        (4, "1.3"),
        (5, "1.3"),
        (6, "1.4"),
        (7, "1.4"),
        (8, "1.4"),
        (9, "1.4"),
        (10, "1.4"),
    ],
)
def test_every_las_point_format_round_trips(tmp_path, fmt, version):
    path = write_las(
        tmp_path / f"pf{fmt}.las",
        terrain_xyz(6000, seed=fmt),
        point_format=fmt,
        version=version if fmt >= 6 or version != "1.0" else "1.2",
    )
    out = tmp_path / f"pf{fmt}.pcvr"
    build_dataset([str(path)], str(out), leaf_size=1000)
    assert_exact(path, out)
    with open_dataset(out) as ds:
        assert ds.meta.las_point_format == fmt


def test_extra_bytes_are_kept(tmp_path):
    h = laspy.LasHeader(point_format=3, version="1.4")
    h.add_extra_dim(laspy.ExtraBytesParams(name="reflectance", type=np.float32))
    h.add_extra_dim(laspy.ExtraBytesParams(name="segment", type=np.uint16))
    h.add_extra_dim(
        laspy.ExtraBytesParams(name="range", type=np.int32, scales=np.array([0.001]), offsets=np.array([10.0]))
    )
    xyz = terrain_xyz(5000, seed=2)
    rec = laspy.ScaleAwarePointRecord.zeros(len(xyz), header=h)
    rec.X, rec.Y, rec.Z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    rec.reflectance = np.linspace(-3, 3, len(xyz)).astype(np.float32)
    rec.segment = (np.arange(len(xyz)) % 77).astype(np.uint16)
    rec.array["range"] = np.arange(len(xyz), dtype=np.int32) * 7 - 9000
    path = tmp_path / "eb.las"
    with laspy.open(str(path), mode="w", header=h) as w:
        w.write_points(rec)
    out = tmp_path / "eb.pcvr"
    build_dataset([str(path)], str(out), leaf_size=800)
    with open_dataset(out) as ds:
        assert "reflectance" in ds.schema.names and "segment" in ds.schema.names
        assert ds.schema.field("range").type == "int32", "scaled extra bytes are stored as their integers"
    back = tmp_path / "back.las"
    subprocess.run([PCVR, "export", str(out), "-o", str(back)], check=True, capture_output=True)
    a, b = laspy.read(str(path)).points.array, laspy.read(str(back)).points.array
    assert a.dtype == b.dtype
    np.testing.assert_array_equal(np.sort(a, order=list(a.dtype.names)), np.sort(b, order=list(b.dtype.names)))
    assert list(laspy.read(str(back)).header.point_format.extra_dimensions)[2].scales[0] == 0.001


@pytest.mark.parametrize("source,limit", [("terrain", "1G"), ("vol_total.laz", "150M")])
def test_node_boxes_are_tight_over_the_subtree_points(tmp_path, source, limit):
    path = write_las(tmp_path / "t.las", terrain_xyz(120_000, seed=12)) if source == "terrain" else DATA / source
    out = tmp_path / "t.pcvr"
    rep = build_dataset([str(path)], str(out), leaf_size=3000 if source == "terrain" else 10_000, memory_limit=limit)
    assert (rep.buckets > 1) == (limit == "150M")
    with open_dataset(out) as ds:
        n = ds.nodes
        for v in range(len(n)):
            pts = np.concatenate([ds.node_xyz_world(d) for d in _subtree(n, v)])
            np.testing.assert_allclose(n.bbox_min[v], pts.min(axis=0), rtol=0, atol=1e-9)
            np.testing.assert_allclose(n.bbox_max[v], pts.max(axis=0), rtol=0, atol=1e-9)


def test_all_equal_points_spread_over_buckets_and_hold_the_limit(tmp_path):
    # ties on every split plane: each level must use another bit of the index, or two buckets
    # would take everything and the build would blow through its memory limit
    n = 3_000_000
    src = write_las(tmp_path / "eq.las", np.tile([[1000, 2000, 300]], (n, 1)))
    out = tmp_path / "eq.pcvr"
    kernels.warm_up()
    buckets, anon_mb, rss_mb = _build_in_child(src, out, 300)
    assert buckets >= 8 and anon_mb <= 300 and rss_mb <= 300 + LIBRARY_PAGES_MB, (buckets, anon_mb, rss_mb)
    with open_dataset(out) as ds:
        sizes = ds.nodes.subtree_count[ds.nodes.depth == 3]
        assert sizes.max() <= 1.05 * sizes.min(), "ties must split evenly"
        assert ds.meta.point_count == n


def test_sample_size_and_duplicate_inputs_are_checked(tmp_path):
    src = write_las(tmp_path / "g.las", terrain_xyz(3000))
    for bad in (0, -5):
        with pytest.raises(UserError, match="--sample-size must be at least 1"):
            build_dataset([str(src)], str(tmp_path / f"s{bad}.pcvr"), sample_size=bad)
    with pytest.raises(UserError, match="given twice"):
        build_dataset([str(src), str(tmp_path / "." / "g.las")], str(tmp_path / "d.pcvr"))
    build_dataset([str(src)], str(tmp_path / "one.pcvr"), leaf_size=500, sample_size=1)
    with open_dataset(tmp_path / "one.pcvr") as ds:
        inner = ~ds.nodes.is_leaf
        assert (ds.nodes.own_count[inner] <= 1).all() and ds.nodes.own_count[inner].sum() >= 1
        assert ds.meta.point_count == 3000


def test_spill_dir_holds_the_spill_and_is_swept(tmp_path):
    path = write_las(tmp_path / "t.las", terrain_xyz(400_000, seed=3))
    spill = tmp_path / "spill"
    spill.mkdir()
    stale = spill / f".pcvr-spill-{socket.gethostname()}-{_dead_pid()}"
    (stale / "junk").mkdir(parents=True)
    other_host = spill / ".pcvr-spill-elsewhere-1"
    other_host.mkdir()
    a, b = tmp_path / "a.pcvr", tmp_path / "b.pcvr"
    build_dataset([str(path)], str(a), leaf_size=5000, memory_limit="140M")
    seen: dict[str, list] = {}

    class Watch(Progress):
        def phase(self, name, total):  # what the spill holds as each phase starts
            seen[name] = [str(p.relative_to(tmp_path)) for p in tmp_path.rglob("f*-*.raw")]
            super().phase(name, total)

    rb = build_dataset(
        [str(path)], str(b), leaf_size=5000, memory_limit="140M", spill_dir=str(spill), progress=Watch(enabled=False)
    )
    assert seen["building"] and all(p.startswith("spill/.pcvr-spill-") for p in seen["building"])
    assert rb.buckets > 1
    assert sorted(p.name for p in spill.iterdir()) == [other_host.name], "own spill removed, this host's dead one swept"
    assert not list(b.parent.glob(".b.pcvr.partial-*"))
    for f in sorted((a / "points").iterdir()):
        assert f.read_bytes() == (b / "points" / f.name).read_bytes()
    with pytest.raises(UserError, match="--spill-dir .*no such directory"):
        build_dataset([str(path)], str(tmp_path / "c.pcvr"), memory_limit="140M", spill_dir=str(tmp_path / "nope"))
    assert not (tmp_path / "c.pcvr").exists() and not list(tmp_path.glob(".c.pcvr.partial-*"))
