"""Picking and measuring at UTM scale on a real built dataset (LAS -> kd-tree -> Arrow), no mocks.

The LAS file has offsets of about 5e6 m and a 1 mm grid; two known points A and B sit among
random ones. Picks must return them exactly (their stored integers) and their distance must
equal the true one to 1e-6 m; nearest and ray searches must agree with brute force over every
point of the dataset (so the bounding-box pruning never misses the answer).
"""
from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest

from protocol.dataset import open_dataset
from services.interaction import transforms as T
from services.interaction.measure import Measurements, distance, measurement_label, point_record
from protocol.crs import crs_unit, geokey_entries, unit_symbol
from services.interaction.picking import CloudIndex, first_on_ray, nearest

OFFSET = (5_123_000.0, 5_987_000.0, 0.0)
SCALE = 0.001
# quantized integers of the two known points (world = int * 0.001 + offset)
A_INT = (123_456, 654_321, 151_234)       # 5_123_123.456, 5_987_654.321, 151.234: above everything
B_INT = (187_654, 612_345, 98_765)


@pytest.fixture(scope="module")
def utm(tmp_path_factory):
    laspy = pytest.importorskip("laspy")
    from services.loader.build import build_dataset
    d = tmp_path_factory.mktemp("utm")
    rng = np.random.default_rng(7)
    n = 6000
    ints = np.c_[rng.integers(100_000, 200_000, n), rng.integers(600_000, 700_000, n), rng.integers(90_000, 110_000, n)]
    ints = np.r_[ints, [A_INT, B_INT]]
    hdr = laspy.LasHeader(point_format=3, version="1.2")
    hdr.offsets, hdr.scales = np.array(OFFSET), np.array([SCALE] * 3)
    las = laspy.LasData(hdr)
    las.X, las.Y, las.Z = ints[:, 0], ints[:, 1], ints[:, 2]
    src = d / "utm.las"
    las.write(str(src))
    out = d / "utm.pcvr"
    build_dataset([str(src)], str(out), leaf_size=400)
    ds = open_dataset(out)
    assert ds.meta.node_count > 7                     # a real tree: pruning has something to prune
    yield {"ds": ds, "ints": ints}
    ds.close()


def world(q):
    return np.asarray(q, np.int64) * SCALE + np.asarray(OFFSET)


def every_point(ds):
    return np.concatenate([ds.node_xyz_int(n) for n in range(len(ds.nodes))])


def test_picks_return_the_stored_points_exactly(utm):
    ix = CloudIndex(utm["ds"])
    nodes = ix.candidates(None)
    for q in (A_INT, B_INT):
        h = nearest(ix, 0, world(q) + [0.0004, -0.0003, 0.0002], 0.5, nodes)
        assert h is not None and h.quantized == q
        assert h.world == tuple(world(q).tolist())
        assert h.offset == pytest.approx(math.sqrt(0.0004**2 + 0.0003**2 + 0.0002**2), abs=1e-8)
        assert h.nodes_read < len(utm["ds"].nodes)    # pruned: not every node was read


def test_distance_at_utm_scale_is_exact(utm):
    ix = CloudIndex(utm["ds"])
    nodes = ix.candidates(None)
    ha = nearest(ix, 0, world(A_INT), 0.01, nodes)
    hb = nearest(ix, 0, world(B_INT), 0.01, nodes)
    m = np.eye(4)
    pa, pb = (point_record(p, h, ix.unit, m, "test") for p, h in (("p1", ha), ("p2", hb)))
    d = distance(pa, pb, [ix.scale], [m])
    dq = [Fraction(b - a) / 1000 for a, b in zip(A_INT, B_INT)]           # exact decimal truth
    true_slope = math.sqrt(sum(float(v * v) for v in dq))
    true_h = math.sqrt(float(dq[0] ** 2 + dq[1] ** 2))
    assert abs(d["slope"] - true_slope) < 1e-6
    assert abs(d["horizontal"] - true_h) < 1e-6
    assert (d["dx"], d["dy"], d["dz"]) == (64.198, -41.976, -52.469)     # b - a, to the millimetre
    assert d["vertical"] == pytest.approx(52.469, abs=1e-9)
    assert d["how"] == "quantized"
    # float32 coordinates (a GPU's) would be off by decimetres here: the test can tell
    f32 = np.linalg.norm(world(B_INT).astype(np.float32) - world(A_INT).astype(np.float32))
    assert abs(f32 - true_slope) > 1e-3


def test_nearest_agrees_with_brute_force(utm):
    ds = utm["ds"]
    ix = CloudIndex(ds)
    pts = every_point(ds) * SCALE + np.asarray(OFFSET)
    rng = np.random.default_rng(3)
    for q in pts[rng.integers(0, len(pts), 25)] + rng.normal(0, 2.0, (25, 3)):
        h = nearest(ix, 0, q, 50.0, ix.candidates(None))
        dd = np.linalg.norm(pts - q, axis=1)
        assert h is not None and h.offset == pytest.approx(dd.min(), abs=1e-9)
    assert nearest(ix, 0, pts[0] + [0, 0, 500.0], 1.0, ix.candidates(None)) is None      # nothing near
    # resident subset: only those nodes' points are candidates
    some = np.array([len(ds.nodes) - 1])
    h = nearest(ix, 0, pts[0], 1e9, some)
    own = ds.node_xyz_world(int(some[0]))
    assert h.node == some[0] and h.offset == pytest.approx(np.linalg.norm(own - pts[0], axis=1).min())


def test_ray_finds_the_first_point_and_agrees_with_brute_force(utm):
    ds = utm["ds"]
    ix = CloudIndex(ds)
    a = world(A_INT)
    # straight down onto A (the highest point): A is first
    h = first_on_ray(ix, 0, a + [0.002, 0, 40.0], [0, 0, -1], 0.01, 0.0, ix.candidates(None))
    assert h is not None and h.quantized == A_INT
    assert h.t == pytest.approx(40.0 - 0.0, abs=1e-6) and h.offset == pytest.approx(0.002, abs=1e-9)
    pts = every_point(ds) * SCALE + np.asarray(OFFSET)
    rng = np.random.default_rng(5)
    for _ in range(10):
        o = pts.mean(axis=0) + rng.normal(0, 30, 3) + [0, 0, 60]
        target = pts[rng.integers(0, len(pts))]
        d = (target - o) / np.linalg.norm(target - o)
        r, tan = 0.3, 0.004
        v = pts - o
        t = v @ d
        perp = np.linalg.norm(v - t[:, None] * d, axis=1)
        ok = (t > 0) & (perp <= r + t * tan)
        h = first_on_ray(ix, 0, o, d, r, tan, ix.candidates(None))
        assert h is not None and h.t == pytest.approx(t[ok].min(), abs=1e-9)
    assert first_on_ray(ix, 0, a + [0, 0, 10], [0, 0, 1], 0.01, 0.0, ix.candidates(None)) is None  # looking up


def test_transformed_cloud_picks_in_world_coordinates(utm):
    """A scene ray through a scaled and rotated cloud lands on the same world point."""
    ix = CloudIndex(utm["ds"])
    lo, hi = utm["ds"].meta.bbox_min, utm["ds"].meta.bbox_max
    m0 = T.translation(-(np.asarray(lo) + np.asarray(hi)) / 2)        # like the launcher's arrangement
    m = T.compose(m0, scale=2.5, rotate={"z": 33.0}, bbox=(lo, hi))
    a_scene = T.to_scene(m, world(A_INT))
    o_scene = a_scene + [0.1, 0.2, 30.0]
    o, d, k = T.ray_to_world(m, o_scene, a_scene - o_scene)
    assert k == pytest.approx(1 / 2.5)
    h = first_on_ray(ix, 0, o, d, 0.01, 0.0, ix.candidates(None))
    assert h is not None and h.quantized == A_INT
    back = T.to_world(m, a_scene)
    assert np.abs(back - world(A_INT)).max() < 1e-6                     # round trip at UTM scale


def test_measurements_persist(tmp_path, utm):
    ix = CloudIndex(utm["ds"])
    path = tmp_path / "interaction.json"
    s = Measurements(path)
    for q in (A_INT, B_INT):
        h = nearest(ix, 0, world(q), 0.01, ix.candidates(None))
        s.add_point(point_record(s.new_point_id(), h, ix.unit, np.eye(4), "test"))
    m = s.measure("p1", "2", [ix.scale], [np.eye(4)])
    s.models["0"] = np.eye(4).ravel().tolist()
    s.save()
    again = Measurements(path)
    assert again.list == [m] and set(again.points) == {"p1", "p2"} and again.new_point_id() == "p3"
    with pytest.raises(ValueError, match="no picked point 'p9'"):
        again.point("p9")


def test_crs_units():
    autzen = ('PROJCS["NAD_1983_HARN_Lambert_Conformal_Conic",GEOGCS["GCS_North_American_1983_HARN",'
              'DATUM["NAD83_HARN",SPHEROID["GRS_1980",6378137,298.257222101]],PRIMEM["Greenwich",0],'
              'UNIT["degree",0.0174532925199433]],PROJECTION["Lambert_Conformal_Conic_2SP"],'
              'PARAMETER["false_easting",1312335.958005249],UNIT["foot",0.3048,AUTHORITY["EPSG","9002"]]]')
    assert crs_unit(autzen) == {"name": "foot", "metres": 0.3048}
    wkt2 = ('PROJCRS["ETRS89 / UTM zone 32N",BASEGEOGCRS["ETRS89",DATUM["x",ELLIPSOID["GRS 1980",6378137,'
            '298.257222101,LENGTHUNIT["metre",1]]],ANGLEUNIT["degree",0.0174532925199433]],CONVERSION["UTM",'
            'METHOD["TM"]],CS[Cartesian,2],AXIS["(E)",east,LENGTHUNIT["metre",1]],AXIS["(N)",north,'
            'LENGTHUNIT["metre",1]]]')
    assert crs_unit(wkt2) == {"name": "metre", "metres": 1.0}
    compound = f'COMPD_CS["x",{autzen},VERT_CS["NAVD88",VERT_DATUM["v",2005],UNIT["metre",1]]]'
    assert crs_unit(compound)["name"] == "foot"
    assert crs_unit(None, [1, 1, 0, 1, 3076, 0, 1, 9001]) == {"name": "metre", "metres": 1.0}
    assert crs_unit(None) == {"name": "unknown", "metres": None}
    # a real directory: several keys, the unit after the projected CRS; a unit stored elsewhere (loc != 0)
    keys = [1, 1, 0, 3, 1024, 0, 1, 1, 3072, 0, 1, 2992, 3076, 0, 1, 9002]
    assert geokey_entries(keys) == {1024: (0, 1), 3072: (0, 2992), 3076: (0, 9002)}
    assert crs_unit(None, keys) == {"name": "foot", "metres": 0.3048}
    assert crs_unit(None, [1, 1, 0, 1, 3076, 34737, 1, 9002])["name"] == "unknown"
    assert geokey_entries([1, 1, 0, 5, 3076, 0, 1]) == {} and geokey_entries(None) == {}


def test_distance_across_two_clouds_goes_through_their_placements():
    a = {"id": "p1", "cloud": 0, "world": [5_000_000.0, 6_000_000.0, 100.0], "quantized": [0, 0, 0]}
    b = {"id": "p2", "cloud": 1, "world": [2_600_000.0, 1_200_000.0, 400.0], "quantized": [0, 0, 0]}
    m0 = T.translation([-5_000_000.0, -6_000_000.0, -100.0])                   # a at the scene origin
    m1 = T.translation([3.0, 4.0, 12.0]) @ T.translation([-2_600_000.0, -1_200_000.0, -400.0])
    d = distance(a, b, [np.full(3, 0.01)] * 2, [m0, m1])
    assert (d["dx"], d["dy"], d["dz"]) == (3.0, 4.0, 12.0)
    assert d["horizontal"] == 5.0 and d["slope"] == 13.0 and d["how"] == "scene placement"
    assert d["azimuth_deg"] == pytest.approx(np.degrees(np.arctan2(3.0, 4.0)))


def test_labels_print_the_distance_to_the_millimetre_with_a_short_unit():
    assert [unit_symbol(n) for n in ("metre", "Meter", "foot", "US survey foot", "Foot_US", "kilometre",
                                     "unknown", None, "chain", "Clarke's foot")] == [
        "m", "m", "ft", "ftUS", "ftUS", "km", "", "", "chain", "Clarke's foot"]
    assert measurement_label({"slope": 12.3454, "unit": "metre"}) == "12.345 m"
    assert measurement_label({"slope": 1234567.0, "unit": "US survey foot"}) == "1234567.000 ftUS"
    assert measurement_label({"slope": 0.0, "unit": "unknown"}) == "0.000"
    assert measurement_label({"unit": "metre"}) == measurement_label({"slope": "far"}) == "?"   # damaged records
