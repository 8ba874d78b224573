"""The scene model without sockets: picks snap to the stored points, measurements are exact at UTM
scale whatever the placement, transforms, and the state kept across a reload of ``interaction.json``."""

from __future__ import annotations

import json
import logging
import math
import time
from fractions import Fraction

import numpy as np
import pytest

from services.interaction import transforms as T
from services.interaction.scene import Scene
from tests.services.interaction.utm import A_INT, B_INT, world


def _arranged(ds) -> np.ndarray:
    """Like the launcher's arrangement: the cloud's box centre at the scene origin."""
    return T.translation(-(np.asarray(ds.meta.bbox_min) + np.asarray(ds.meta.bbox_max)) / 2)


@pytest.fixture
def path(tmp_path):
    return tmp_path / "interaction.json"


def _reopen(utm, path) -> Scene:
    """The scene a (re)started interaction service builds from the run dir."""
    return Scene([utm["path"]], [_arranged(utm["ds"]).ravel().tolist()], path)


@pytest.fixture
def scene(utm, path):
    s = _reopen(utm, path)
    yield s
    s.close()


def _file(path) -> dict:
    return json.loads(path.read_text())


def test_a_pick_snaps_to_the_stored_point_and_is_saved(scene, path):
    rec = scene.pick_point(world(A_INT) + [0.0004, -0.0003, 0.0002])
    assert rec["id"] == "p1" and rec["cloud"] == 0 and rec["quantized"] == list(A_INT)
    assert rec["world"] == world(A_INT).tolist() and rec["how"] == "pick world" and rec["unit"] == "unknown"
    assert rec["scene"] == T.to_scene(scene.models[0], world(A_INT)).tolist()
    assert rec["offset"] == pytest.approx(math.sqrt(0.0004**2 + 0.0003**2 + 0.0002**2), abs=1e-8)
    assert rec["pick_ms"] >= 0 and rec["nodes_read"] >= 1
    assert scene.points == {"p1": rec} and _file(path)["points"] == {"p1": rec}
    b = scene.pick_point(T.to_scene(scene.models[0], world(B_INT)), frame="scene")
    assert b["id"] == "p2" and b["quantized"] == list(B_INT) and b["how"] == "pick scene"
    scene.resident = {0: np.array([rec["node"]])}
    assert scene.pick_point(world(A_INT), scope="resident")["quantized"] == list(A_INT)


def test_a_pick_names_what_it_could_not_do(scene):
    with pytest.raises(
        ValueError, match=r"no data point within 1 coordinate unit \(the dataset's CRS names no unit\) of \("
    ):
        scene.pick_point(world(A_INT) + [0, 0, 500.0])
    with pytest.raises(ValueError, match="render has reported no resident nodes of cloud 0 yet"):
        scene.pick_point(world(A_INT), scope="resident")
    with pytest.raises(ValueError, match="scope must be resident or all"):
        scene.pick_point(world(A_INT), scope="visible")
    with pytest.raises(ValueError, match="frame must be world or scene"):
        scene.pick_point(world(A_INT), frame="eye")
    with pytest.raises(ValueError, match="radius must be a positive number"):
        scene.pick_point(world(A_INT), radius=0)
    with pytest.raises(ValueError, match="there is no cloud 1"):
        scene.pick_point(world(A_INT), cloud=1)
    assert scene.points == {}


def test_a_ray_pick_meets_the_first_point_through_the_clouds_placement(scene):
    scene.transform(0, scale=2.5, rotate_z=33.0)
    a_scene = T.to_scene(scene.models[0], world(A_INT))
    o = a_scene + [0.1, 0.2, 30.0]

    def no_view():
        raise AssertionError("a world radius needs no focal length")

    rec = scene.pick_ray(o, a_scene - o, radius=0.01, scope="all", focal_px=no_view)
    assert rec["quantized"] == list(A_INT) and rec["how"] == "ray"
    assert rec["ray_t"] == pytest.approx(np.linalg.norm(o - a_scene) / 2.5, abs=1e-6)  # world units
    with pytest.raises(ValueError, match="give the pick radius in world units"):
        scene.pick_ray(o, a_scene - o, scope="all")  # the default is a pixel radius
    scene.resident = {0: np.arange(len(scene.index[0].nodes))}
    rec = scene.pick_ray(o, a_scene - o, focal_px=lambda: 1000.0, how="trigger")
    assert rec["id"] == "p2" and rec["quantized"] == list(A_INT) and rec["how"] == "trigger"
    with pytest.raises(ValueError, match="direction must not be zero"):
        scene.pick_ray(o, [0, 0, 0], radius=0.01)
    with pytest.raises(ValueError, match="no data point within 6 px of the ray"):
        scene.pick_ray(o, [0, 0, 1], focal_px=lambda: 1000.0)  # looking up


def test_a_measurement_is_exact_at_utm_scale_through_the_stored_integers(scene, path, monkeypatch):
    monkeypatch.setattr(scene.index[0], "unit", {"name": "metre", "metres": 1.0})
    scene.pick_point(world(A_INT))
    scene.pick_point(world(B_INT))
    m = scene.measure("p1", "2")
    dq = [Fraction(b - a) / 1000 for a, b in zip(A_INT, B_INT, strict=True)]  # exact decimal truth
    true_slope = math.sqrt(sum(float(v * v) for v in dq))
    assert (m["id"], m["a"], m["b"], m["how"], m["unit"]) == ("m1", "p1", "p2", "quantized", "metre")
    assert (m["dx"], m["dy"], m["dz"]) == (64.198, -41.976, -52.469)  # b - a, to the millimetre
    assert abs(m["slope"] - true_slope) < 1e-6 and m["slope_m"] == m["slope"] and m["metres_per_unit"] == 1.0
    scene.transform(0, scale=3.0, rotate_z=45.0)  # placement never changes a distance
    m2 = scene.measure("p1", "p2")
    assert m2["id"] == "m2" and all(m2[k] == m[k] for k in ("dx", "dy", "dz", "horizontal", "vertical", "slope"))
    assert scene.measurements == [m, m2] and _file(path)["measurements"] == [m, m2]
    with pytest.raises(ValueError, match=r"no picked point 'p9' \(picked: p1, p2\)"):
        scene.measure("p1", "p9")
    assert len(scene.measurements) == 2


def test_the_trigger_measures_from_the_point_waiting_for_a_second(scene):
    p1 = scene.pick_point(world(A_INT))["id"]
    assert scene.measure_from_pending(p1) is None and scene.pending == p1
    assert scene.measure_from_pending(p1) is None and scene.pending == p1  # the same point twice
    assert np.array_equal(scene.teleport_target(), T.to_scene(scene.models[0], world(A_INT)))
    p2 = scene.pick_point(world(B_INT))["id"]
    m = scene.measure_from_pending(p2)
    assert (m["a"], m["b"]) == (p1, p2) and scene.pending is None and scene.measurements == [m]
    assert np.array_equal(scene.teleport_target(), T.to_scene(scene.models[0], world(B_INT)))  # the last one
    scene.clear()
    with pytest.raises(ValueError, match="pick a point first"):
        scene.teleport_target()


def test_a_transform_places_the_cloud_about_its_centre_and_is_saved_at_once(scene, path, utm):
    m0 = scene.initial[0]
    lo, hi = utm["ds"].meta.bbox_min, utm["ds"].meta.bbox_max
    out = scene.transform(0, rotate_z=90.0, scale=0.5)
    assert out["cloud"] == 0 and out["rotate_z_deg"] == pytest.approx(90.0) and out["scale"] == pytest.approx(0.5)
    assert np.allclose(out["centre"], T.centre(m0, lo, hi), atol=1e-6)
    assert out["matrix"] == scene.models[0].ravel().tolist()
    assert scene.moved() == [(0, out["matrix"])] and _file(path)["models"] == {"0": out["matrix"]}
    moved = T.translation([1.0, 2.0, 3.0]) @ m0
    assert scene.transform(0, matrix=moved.ravel().tolist())["matrix"] == moved.ravel().tolist()
    with pytest.raises(ValueError, match="finite affine"):
        scene.transform(0, matrix=[0.0] * 16)
    assert np.array_equal(scene.models[0], moved)
    scene.transform(0, reset=True)
    assert np.array_equal(scene.models[0], m0) and scene.moved() == [] and _file(path)["models"] == {}
    # a stream (a drag): saved at most twice a second, and on close
    scene.models_saved = time.monotonic()  # as if a save had just happened
    scene.transform(0, scale=2.0, stream=True)
    scene.save_models()
    assert _file(path)["models"] == {}
    scene.save_models(force=True)
    assert _file(path)["models"] == {"0": scene.models[0].ravel().tolist()}


def test_the_state_persists_across_a_reload(scene, path, utm):
    scene.pick_point(world(A_INT))
    scene.pick_point(world(B_INT))
    m = scene.measure("p1", "2")
    scene.transform(0, rotate_z=30.0)
    scene.measure_from_pending("p2")
    again = _reopen(utm, path)
    try:
        assert again.measurements == [m] and again.points == scene.points and set(again.points) == {"p1", "p2"}
        assert np.array_equal(again.models[0], scene.models[0]) and again.pending is None
        assert again.pick_point(world(A_INT))["id"] == "p3" and again.measure("p1", "p3")["id"] == "m2"
        with pytest.raises(ValueError, match="no picked point 'p9'"):
            again.point("p9")
    finally:
        again.close()
    assert not list(path.parent.glob("*.corrupt-*"))


def test_clear_forgets_points_and_measurements_but_not_the_placement(scene, path, utm):
    scene.pick_point(world(A_INT))
    scene.pick_point(world(B_INT))
    scene.measure("p1", "p2")
    scene.transform(0, scale=2.0)
    scene.measure_from_pending("p2")
    assert scene.clear() == 1
    assert scene.points == {} and scene.measurements == [] and scene.pending is None
    assert scene.clear() == 0
    again = _reopen(utm, path)
    try:
        assert again.points == {} and again.measurements == [] and np.array_equal(again.models[0], scene.models[0])
        assert again.pick_point(world(A_INT))["id"] == "p3"  # ids are never reused
    finally:
        again.close()


def test_the_overlay_shows_every_point_and_a_labelled_line_per_measurement(scene):
    empty = scene.overlay_key()
    assert [len(a) for a in scene.overlay()] == [0, 0, 0, 0]
    scene.pick_point(world(A_INT))
    scene.pick_point(world(B_INT))
    m = scene.measure("p1", "p2")
    o = scene.overlay()
    assert o.clouds.dtype == np.int32 and o.clouds.tolist() == [0, 0]
    assert o.world.dtype == np.float64 and o.world.tolist() == [world(A_INT).tolist(), world(B_INT).tolist()]
    assert o.segments.dtype == np.int32 and o.segments.tolist() == [[0, 1]] and o.labels == [f"{m['slope']:.3f}"]
    key = scene.overlay_key()
    assert key != empty and scene.overlay_key() == key
    scene.measurements.append({"id": "m9", "a": "p1", "b": "p7", "slope": 1.0})  # a point that is gone
    assert scene.overlay().segments.tolist() == [[0, 1]] and scene.overlay_key() != key


def test_a_corrupt_state_file_is_renamed_aside_with_a_warning(utm, path, caplog):
    path.write_text('{"points": {"p1": ')
    with caplog.at_level(logging.WARNING):
        s = _reopen(utm, path)
    try:
        aside = list(path.parent.glob("interaction.json.corrupt-*"))
        assert len(aside) == 1 and aside[0].read_text() == '{"points": {"p1": '
        assert not path.exists() and s.points == {} and s.moved() == []
        assert any("corrupt" in r.getMessage() and aside[0].name in r.getMessage() for r in caplog.records)
        s.transform(0, scale=2.0)  # the next save writes a fresh file, the bad one stays
        assert _file(path)["models"]["0"][0] == 2.0 and aside[0].exists()
    finally:
        s.close()
    path.write_text("[1, 2]")  # valid JSON, but not the state object
    with caplog.at_level(logging.WARNING):
        _reopen(utm, path).close()
    assert not path.exists() and len(list(path.parent.glob("interaction.json.corrupt-*"))) >= 1
