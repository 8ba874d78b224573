"""Distances between picked points the way a surveyor reads them, exact at UTM scale: two points
of one cloud are differenced in their stored integers, two clouds through their placements."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest

from protocol.crs import unit_symbol
from services.interaction import transforms as T
from services.interaction.measure import distance, measurement, measurement_label, point_record
from services.interaction.picking import CloudIndex, nearest
from tests.services.interaction.utm import A_INT, B_INT, world


def test_distance_at_utm_scale_is_exact(utm):
    ix = CloudIndex(utm["ds"])
    nodes = ix.candidates(None)
    ha = nearest(ix, 0, world(A_INT), 0.01, nodes)
    hb = nearest(ix, 0, world(B_INT), 0.01, nodes)
    m = np.eye(4)
    pa, pb = (point_record(p, h, ix.unit, m, "test") for p, h in (("p1", ha), ("p2", hb)))
    d = distance(pa, pb, [ix.scale], [m])
    dq = [Fraction(b - a) / 1000 for a, b in zip(A_INT, B_INT, strict=True)]  # exact decimal truth
    true_slope = math.sqrt(sum(float(v * v) for v in dq))
    true_h = math.sqrt(float(dq[0] ** 2 + dq[1] ** 2))
    assert abs(d["slope"] - true_slope) < 1e-6
    assert abs(d["horizontal"] - true_h) < 1e-6
    assert (d["dx"], d["dy"], d["dz"]) == (64.198, -41.976, -52.469)  # b - a, to the millimetre
    assert d["vertical"] == pytest.approx(52.469, abs=1e-9)
    assert d["how"] == "quantized"
    # float32 coordinates (a GPU's) would be off by decimetres here: the test can tell
    f32 = np.linalg.norm(world(B_INT).astype(np.float32) - world(A_INT).astype(np.float32))
    assert abs(f32 - true_slope) > 1e-3


def test_distance_across_two_clouds_goes_through_their_placements():
    a = {"id": "p1", "cloud": 0, "world": [5_000_000.0, 6_000_000.0, 100.0], "quantized": [0, 0, 0]}
    b = {"id": "p2", "cloud": 1, "world": [2_600_000.0, 1_200_000.0, 400.0], "quantized": [0, 0, 0]}
    m0 = T.translation([-5_000_000.0, -6_000_000.0, -100.0])  # a at the scene origin
    m1 = T.translation([3.0, 4.0, 12.0]) @ T.translation([-2_600_000.0, -1_200_000.0, -400.0])
    d = distance(a, b, [np.full(3, 0.01)] * 2, [m0, m1])
    assert (d["dx"], d["dy"], d["dz"]) == (3.0, 4.0, 12.0)
    assert d["horizontal"] == 5.0 and d["slope"] == 13.0 and d["how"] == "scene placement"
    assert d["azimuth_deg"] == pytest.approx(np.degrees(np.arctan2(3.0, 4.0)))


def test_labels_print_the_distance_to_the_millimetre_with_a_short_unit():
    assert [
        unit_symbol(n)
        for n in (
            "metre",
            "Meter",
            "foot",
            "US survey foot",
            "Foot_US",
            "kilometre",
            "unknown",
            None,
            "chain",
            "Clarke's foot",
        )
    ] == ["m", "m", "ft", "ftUS", "ftUS", "km", "", "", "chain", "Clarke's foot"]
    assert measurement_label({"slope": 12.3454, "unit": "metre"}) == "12.345 m"
    assert measurement_label({"slope": 1234567.0, "unit": "US survey foot"}) == "1234567.000 ftUS"
    assert measurement_label({"slope": 0.0, "unit": "unknown"}) == "0.000"
    assert measurement_label({"unit": "metre"}) == measurement_label({"slope": "far"}) == "?"  # damaged records


def test_a_measurement_record_carries_both_points_and_metres_when_the_unit_has_a_length():
    a = {"id": "p1", "cloud": 0, "world": [10.0, 20.0, 1.0], "quantized": [0, 0, 0], "unit": "foot"}
    b = {"id": "p2", "cloud": 0, "world": [13.0, 24.0, 1.0], "quantized": [300, 400, 0], "unit": "foot"}
    m = measurement("m4", a, b, [np.full(3, 0.01)], [np.eye(4)], {"name": "foot", "metres": 0.3048})
    assert list(m) == [
        "id",
        "a",
        "b",
        "dx",
        "dy",
        "dz",
        "horizontal",
        "vertical",
        "slope",
        "slope_angle_deg",
        "azimuth_deg",
        "how",
        "unit",
        "world_a",
        "world_b",
        "cloud_a",
        "cloud_b",
        "metres_per_unit",
        "horizontal_m",
        "vertical_m",
        "slope_m",
    ]
    assert m["id"] == "m4" and m["slope"] == 5.0 and m["unit"] == "foot" and m["slope_m"] == 5.0 * 0.3048
    assert (m["world_a"], m["world_b"], m["cloud_a"], m["cloud_b"]) == (a["world"], b["world"], 0, 0)
    plain = measurement("m5", a, b, [np.full(3, 0.01)], [np.eye(4)], {"name": "unknown", "metres": None})
    assert "slope_m" not in plain and "metres_per_unit" not in plain and plain["slope"] == 5.0
