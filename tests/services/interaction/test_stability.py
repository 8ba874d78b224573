"""Picking and measuring at the extremes: the same integers placed at offsets 0 to 1e8 m pick the
same point and measure 1 mm as exactly 0.001; a cloud scaled by 1e-3 or 1e3 through its model
matrix picks the point it picks unscaled, by position and by ray from a proportionally scaled pose."""

from __future__ import annotations

import numpy as np
import pytest

from services.interaction import transforms as T
from services.interaction.scene import Scene

OFFSETS = (0.0, 1e5, 1e6, 1e7, 1e8)
SCALE = 0.001
A = (150_000, 50_000, 30_000)  # above every other point: a ray straight down meets it first
B = (150_001, 50_000, 30_000)  # 1 mm east of A


def _offset(off: float) -> np.ndarray:
    return np.array([off, -off, off / 100])


def _world(q, off: float) -> np.ndarray:
    return np.asarray(q, np.int64) * SCALE + _offset(off)


@pytest.fixture(scope="module")
def clouds(tmp_path_factory):
    """One dataset per offset, each of the same integers (a 1 mm grid) and so the same points."""
    pytest.importorskip("laspy")
    from services.loader.build import build_dataset
    from tests.services.loader.las_fixtures import write_las

    d = tmp_path_factory.mktemp("offsets")
    rng = np.random.default_rng(3)
    ints = np.c_[rng.integers(100_000, 200_000, 4000), rng.integers(0, 100_000, 4000), rng.integers(0, 20_000, 4000)]
    ints = np.r_[ints, [A, B]]
    paths = {}
    for off in OFFSETS:
        las = write_las(d / f"o{off:g}.las", ints, scale=(SCALE,) * 3, offset=tuple(_offset(off)))
        paths[off] = str(d / f"o{off:g}.pcvr")
        build_dataset([str(las)], paths[off], leaf_size=500)
    return paths


def _scene(path: str) -> Scene:
    """As the launcher arranges one cloud: its box centre at the scene origin."""
    from protocol.dataset import open_dataset

    with open_dataset(path) as ds:
        centre = (np.asarray(ds.meta.bbox_min) + np.asarray(ds.meta.bbox_max)) / 2
    return Scene([path], [T.translation(-centre).ravel().tolist()])


def _down_ray(scene: Scene, above: np.ndarray, **kw) -> dict:
    """A ray pick straight down from ``above`` (world), asked in scene coordinates."""
    model = scene.models[0]
    origin = T.to_scene(model, above)
    direction = T.to_scene(model, above - [0.0, 0.0, 1.0]) - origin
    return scene.pick_ray(origin, direction, frame="scene", scope="all", **kw)


def test_picks_and_a_1_mm_measure_are_identical_at_every_offset(clouds):
    first = None
    for off in OFFSETS:
        s = _scene(clouds[off])
        try:
            a = s.pick_point(_world(A, off) + [0.0003, -0.0002, 0.0001])
            b = s.pick_point(_world(B, off))
            ray = _down_ray(s, _world(A, off) + [0.0, 0.0, 5.0], radius=0.0004)
            m = s.measure(a["id"], b["id"])
        finally:
            s.close()
        assert a["quantized"] == list(A) and b["quantized"] == list(B) and ray["quantized"] == list(A)
        assert a["world"] == _world(A, off).tolist(), f"offset {off:g}"
        assert (m["dx"], m["dy"], m["dz"], m["slope"]) == (0.001, 0.0, 0.0, 0.001), f"offset {off:g}: {m}"
        here = (a["node"], a["index"], ray["node"], ray["index"], np.round(a["scene"], 6).tolist())
        first = first or here
        assert here == first, f"offset {off:g} picks another point than offset 0"


@pytest.mark.parametrize("scale", [1e-3, 1e3])
def test_a_scaled_cloud_picks_what_it_picks_unscaled(clouds, scale):
    path = clouds[1e6]
    base = _scene(path)
    scaled = _scene(path)
    try:
        scaled.transform(0, scale=scale)
        assert T.uniform_scale(scaled.models[0]) == pytest.approx(scale)
        above = _world(A, 1e6) + [0.0, 0.0, 1.0]  # 1 m up; 0.5 px at 1000 px focal: 0.5 mm at A, B outside
        want = _down_ray(base, above, radius_px=0.5, focal_px=lambda: 1000.0)
        got = _down_ray(scaled, above, radius_px=0.5, focal_px=lambda: 1000.0)
        assert (got["node"], got["index"], got["quantized"]) == (want["node"], want["index"], list(A))
        assert got["ray_t"] == pytest.approx(want["ray_t"], rel=1e-9)  # world units: the placement is not in it
        near_a = T.to_scene(scaled.models[0], _world(A, 1e6) + [0.0003, 0.0, 0.0])
        a = scaled.pick_point(near_a, frame="scene")
        b = scaled.pick_point(T.to_scene(scaled.models[0], _world(B, 1e6)), frame="scene")
        assert a["quantized"] == list(A) and b["quantized"] == list(B)
        assert a["world"] == _world(A, 1e6).tolist()
        assert scaled.measure(a["id"], b["id"])["slope"] == 0.001  # a placement never changes a measure
    finally:
        base.close()
        scaled.close()
