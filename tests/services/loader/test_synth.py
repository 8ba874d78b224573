"""`pcvr synth`: deterministic, structured, UTM-placed, CRS-tagged, streamed."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import laspy
import numpy as np
import pytest

from services.loader.sources import open_source
from services.loader.synth import BLOCK, DEFAULT_ORIGIN, EPSG, Town, scene_side, synthesize
from services.runtime.errors import UserError

PCVR = str(Path(sys.executable).with_name("pcvr"))


def test_same_seed_same_points_whatever_the_chunk(tmp_path):
    n = BLOCK + 12_345  # more than one RNG block, not a multiple of anything
    synthesize(str(tmp_path / "a.las"), n, seed=7, chunk=100_000)
    synthesize(str(tmp_path / "b.las"), n, seed=7, chunk=33_333)
    synthesize(str(tmp_path / "c.las"), n, seed=8)
    a, b, c = (laspy.read(str(tmp_path / f"{k}.las")) for k in "abc")
    assert len(a.points) == n and a.header.point_count == n
    assert np.array_equal(a.points.array, b.points.array)
    assert not np.array_equal(a.points.array["X"], c.points.array["X"])


@pytest.mark.parametrize("order", ["scan", "random"])
def test_a_point_is_the_same_however_it_is_asked_for(order):
    """A range starts in the cell of its first point and follows the curve from there; points
    asked for by number jump between cells in any order: the records must not differ."""
    n = 50_000_000
    town = Town(n, seed=5, order=order)
    start = n // 3 - 40_000  # a run that crosses cells of the curve
    run = town.records(start, 80_000)
    picked = np.random.default_rng(2).permutation(80_000)[:20_000]
    assert np.array_equal(town.records_at(start + picked), run[picked])
    far = np.array([n - 1, 0, n // 2, 1, n - 2], np.int64)
    assert np.array_equal(town.records_at(far), np.concatenate([town.records(int(i), 1) for i in far]))


def test_scene_has_every_class_at_utm_coordinates(tmp_path):
    n = 200_000
    synthesize(str(tmp_path / "s.las"), n, seed=1)
    las = laspy.read(str(tmp_path / "s.las"))
    h = las.header
    assert str(h.version) == "1.2" and h.point_format.id == 3
    assert np.allclose(h.scales, 0.001)
    cls, counts = np.unique(np.asarray(las.classification), return_counts=True)
    share = dict(zip(cls.tolist(), (counts / n).tolist()))
    assert set(share) == {2, 3, 4, 5, 6, 14, 15}
    assert 0.40 < share[2] < 0.55 and 0.25 < share[6] < 0.35 and 0.10 < share[5] < 0.18
    e0, n0, h0 = DEFAULT_ORIGIN
    side = scene_side(n)
    x, y, z = np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)
    assert e0 - 10 < x.min() and x.max() < e0 + side + 10
    assert n0 - 10 < y.min() and y.max() < n0 + side + 10
    assert h0 - 40 < z.min() and z.max() < h0 + 100
    ground = np.asarray(las.classification) == 2
    roofs = np.asarray(las.classification) == 6
    assert np.median(z[roofs]) > np.median(z[ground]) + 2  # buildings stand on the terrain
    wires = np.asarray(las.classification) == 14
    assert z[wires].min() > np.percentile(z[ground], 1) + 5  # wires hang in the air
    red, green = np.asarray(las.red, np.float64), np.asarray(las.green, np.float64)
    veg = np.asarray(las.classification) == 5
    assert green[veg].mean() > red[veg].mean() + 5000  # trees are green
    assert np.asarray(las.intensity).min() > 0
    assert np.all(np.diff(np.asarray(las.gps_time)) > 0)
    rn, nr = np.asarray(las.return_number), np.asarray(las.number_of_returns)
    assert np.all((rn >= 1) & (rn <= nr)) and nr[veg].max() > 1


def test_crs_round_trips_through_the_reader(tmp_path):
    synthesize(str(tmp_path / "s.laz"), 5_000, seed=2)
    src = open_source(str(tmp_path / "s.laz"))
    assert 'AUTHORITY["EPSG","32632"]]' in src.info.crs_wkt
    assert EPSG in src.info.crs_geotiff_keys
    assert {(v["user_id"], v["record_id"]) for v in src.info.extra["crs_vlrs"]} == {
        ("LASF_Projection", 2112),
        ("LASF_Projection", 34735),
    }
    assert src.info.format.startswith("LAZ 1.2 point format 3")


@pytest.mark.parametrize("fmt", [0, 1, 6, 8])
def test_other_point_formats(tmp_path, fmt):
    synthesize(str(tmp_path / "f.las"), 3_000, seed=3, point_format=fmt, origin=(300000.0, 4000000.0, 10.0))
    las = laspy.read(str(tmp_path / "f.las"))
    assert las.header.point_format.id == fmt
    assert str(las.header.version) == ("1.4" if fmt >= 6 else "1.2")
    assert las.x.min() >= 300000 and las.y.min() >= 4000000
    assert set(np.unique(np.asarray(las.classification)).tolist()) >= {2, 6}


def test_bad_arguments_are_one_sentence(tmp_path):
    with pytest.raises(UserError, match="must end in .las or .laz"):
        synthesize(str(tmp_path / "x.ply"), 10)
    with pytest.raises(UserError, match="--points must be at least 1"):
        synthesize(str(tmp_path / "x.las"), 0)
    with pytest.raises(UserError, match="does not fit the 32-bit grid"):
        synthesize(str(tmp_path / "x.las"), 10, scale=1e-8)
    assert not list(tmp_path.iterdir())  # nothing half-written left behind


_CHILD = """
import resource, sys
from services.loader.synth import synthesize
synthesize(sys.argv[1], int(sys.argv[2]), seed=1, chunk=200_000)
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
"""


def _peak_kib(tmp_path: Path, n: int) -> int:
    r = subprocess.run(
        [sys.executable, "-c", _CHILD, str(tmp_path / f"m{n}.las"), str(n)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=Path(__file__).parents[3],
    )
    assert r.returncode == 0, r.stderr
    return int(r.stdout.strip())


def test_memory_does_not_grow_with_the_point_count(tmp_path):
    small = _peak_kib(tmp_path, 2 * BLOCK)
    big = _peak_kib(tmp_path, 4_000_000)  # 136 MB of LAS records if held at once
    assert (tmp_path / "m4000000.las").stat().st_size > 4_000_000 * 34
    assert big < small + 40 * 1024, (small, big)


def test_cli(tmp_path):
    r = subprocess.run(
        [PCVR, "synth", str(tmp_path / "c.laz"), "--points", "20k", "--seed", "4"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    assert "wrote 20,000 points" in r.stdout and "EPSG:32632" in r.stdout
    assert laspy.read(str(tmp_path / "c.laz")).header.point_count == 20_000
    r = subprocess.run(
        [PCVR, "synth", str(tmp_path / "c.txt"), "--points", "10"], capture_output=True, text=True, timeout=120
    )
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0 and "Traceback" not in r.stderr


def test_scan_order_is_the_same_town_in_another_order():
    n = 2_000_000
    scan, rand = Town(n, seed=3, order="scan"), Town(n, seed=3, order="random")
    a, b = scan.records(0, n), rand.records(0, n)
    for c in ("X", "Y", "Z"):  # the same box
        assert abs(np.percentile(a[c], 0.5) - np.percentile(b[c], 0.5)) * scan.scale < 3.0
        assert abs(np.percentile(a[c], 99.5) - np.percentile(b[c], 99.5)) * scan.scale < 3.0
    ca, cb = (np.bincount(r["raw_classification"], minlength=16) / n for r in (a, b))
    assert np.abs(ca - cb).max() < 0.005, "the same share of every class"
    cells = 8
    dens = [np.histogram2d(r["X"], r["Y"], bins=cells)[0] / n for r in (a, b)]
    assert np.abs(dens[0] - dens[1]).max() < 0.25 / cells**2, "the same density over the town"


def test_scan_order_keeps_consecutive_points_together():
    """As a survey's strips or tiles: a run of points covers a patch of the town, not all of it."""
    n = 100_000_000
    scan, rand = Town(n, seed=3, order="scan"), Town(n, seed=3, order="random")

    def patch(town, start):  # the share of the town the middle 90 % of a run of points covers
        r = town.records(start, 100_000)
        ext = [np.subtract(*np.percentile(r[c], [95, 5])) * town.scale for c in ("X", "Y")]
        return ext[0] * ext[1] / town.side**2

    starts = range(n // 16, n, n // 8)
    assert max(patch(scan, s) for s in starts) < 0.02
    assert min(patch(rand, s) for s in starts) > 0.6
