"""Picking at UTM scale on a real built dataset, no mocks: picks return the stored points exactly,
and nearest and ray searches agree with brute force over every point of the dataset (so the
bounding-box pruning never misses the answer).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from protocol.crs import crs_unit, geokey_entries
from services.interaction import transforms as T
from services.interaction.picking import CloudIndex, first_on_ray, nearest
from tests.services.interaction.utm import A_INT, B_INT, OFFSET, SCALE, world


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
        assert h.nodes_read < len(utm["ds"].nodes)  # pruned: not every node was read


def test_nearest_agrees_with_brute_force(utm):
    ds = utm["ds"]
    ix = CloudIndex(ds)
    pts = every_point(ds) * SCALE + np.asarray(OFFSET)
    rng = np.random.default_rng(3)
    for q in pts[rng.integers(0, len(pts), 25)] + rng.normal(0, 2.0, (25, 3)):
        h = nearest(ix, 0, q, 50.0, ix.candidates(None))
        dd = np.linalg.norm(pts - q, axis=1)
        assert h is not None and h.offset == pytest.approx(dd.min(), abs=1e-9)
    assert nearest(ix, 0, pts[0] + [0, 0, 500.0], 1.0, ix.candidates(None)) is None  # nothing near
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
    m0 = T.translation(-(np.asarray(lo) + np.asarray(hi)) / 2)  # like the launcher's arrangement
    m = T.compose(m0, scale=2.5, rotate={"z": 33.0}, bbox=(lo, hi))
    a_scene = T.to_scene(m, world(A_INT))
    o_scene = a_scene + [0.1, 0.2, 30.0]
    o, d, k = T.ray_to_world(m, o_scene, a_scene - o_scene)
    assert k == pytest.approx(1 / 2.5)
    h = first_on_ray(ix, 0, o, d, 0.01, 0.0, ix.candidates(None))
    assert h is not None and h.quantized == A_INT
    back = T.to_world(m, a_scene)
    assert np.abs(back - world(A_INT)).max() < 1e-6  # round trip at UTM scale


def test_crs_units():
    autzen = (
        'PROJCS["NAD_1983_HARN_Lambert_Conformal_Conic",GEOGCS["GCS_North_American_1983_HARN",'
        'DATUM["NAD83_HARN",SPHEROID["GRS_1980",6378137,298.257222101]],PRIMEM["Greenwich",0],'
        'UNIT["degree",0.0174532925199433]],PROJECTION["Lambert_Conformal_Conic_2SP"],'
        'PARAMETER["false_easting",1312335.958005249],UNIT["foot",0.3048,AUTHORITY["EPSG","9002"]]]'
    )
    assert crs_unit(autzen) == {"name": "foot", "metres": 0.3048}
    wkt2 = (
        'PROJCRS["ETRS89 / UTM zone 32N",BASEGEOGCRS["ETRS89",DATUM["x",ELLIPSOID["GRS 1980",6378137,'
        '298.257222101,LENGTHUNIT["metre",1]]],ANGLEUNIT["degree",0.0174532925199433]],CONVERSION["UTM",'
        'METHOD["TM"]],CS[Cartesian,2],AXIS["(E)",east,LENGTHUNIT["metre",1]],AXIS["(N)",north,'
        'LENGTHUNIT["metre",1]]]'
    )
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
