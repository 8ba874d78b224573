"""The pipeline at the extremes of extent: clouds with no extent, or almost none, are drawn from
the start pose the simulated HMD picks for them (real EGL renders on llvmpipe)."""

from __future__ import annotations

import numpy as np
import pytest

from services.render.hmd.simulated import SimulatedHMD
from services.render.pipeline import PointPipeline
from services.render.point_renderer import EyeView, NodeDraw
from services.render.viewer import eye_views

from .conftest import base_config, rgba, slot_bytes
from .test_render import covered


def _start_frame(gl_ctx, points: np.ndarray, scene: dict):
    """Both eyes of the first frame the simulated HMD shows for ``scene``, with ``points`` drawn."""
    hmd = SimulatedHMD(scale=0.1, scene=scene)
    pipe = PointPipeline(gl_ctx, hmd.size, base_config(point_size_px=4.0), capacity_points=len(points) + 10)
    try:
        origin = points.min(axis=0)
        rel = (points - origin).astype(np.float32)
        assert pipe.upload(
            1, "rgba8", len(rel), slot_bytes("rgba8", rel, rgba(len(rel), (255, 0, 0))), origin, np.eye(4), 0, "rgb"
        )
        head = hmd.wait_poses().head
        views, projs, tans = eye_views(hmd, head)
        pipe.render([EyeView(views[e], pipe.eye_projection(tans[e], projs[e]), None) for e in (0, 1)], [NodeDraw(1)])
        return head, [pipe.read_eye(e) for e in (0, 1)]
    finally:
        pipe.release()


@pytest.mark.parametrize("count", [1, 5000])
def test_a_cloud_without_extent_starts_in_view_at_a_sensible_distance(gl_ctx, count):
    at = np.array([0.0, 0.0, 0.0])
    points = np.tile(at, (count, 1))  # one point, or every point equal (the scene box arrange makes)
    head, imgs = _start_frame(gl_ctx, points, {"bbox_min": at.tolist(), "bbox_max": at.tolist()})
    distance = float(np.linalg.norm(head[:3, 3] - at))
    assert 0.5 <= distance <= 5.0, f"the head starts {distance:.3f} from the point"
    for img in imgs:
        assert covered(img).any(), "the point is not drawn in the first frame"


def _render_at_offset(gl_ctx, offset: np.ndarray, **cfg) -> list[np.ndarray]:
    """Two overlapping point planes and a line of points, placed at ``offset`` in the scene and
    viewed from ``offset`` + (0, 0, 0): what the viewer sees must not depend on where it is."""
    from services.render.pipeline import look_at, perspective

    pipe = PointPipeline(gl_ctx, (128, 128), base_config(**cfg), capacity_points=40_000)
    try:
        rng = np.random.default_rng(5)
        for key, (z, color) in enumerate([(-10.0, (255, 0, 0)), (-10.5, (0, 0, 255))], start=1):
            pos = np.c_[rng.uniform(-4, 4, (6000, 2)), np.zeros(6000)].astype(np.float32)
            origin = offset + np.array([0.0, 0.0, z])  # float64 node origin, float32 positions inside
            pipe.upload(
                key, "rgba8", len(pos), slot_bytes("rgba8", pos, rgba(len(pos), color)), origin, np.eye(4), 0, "rgb"
            )
        eye = offset + np.array([0.3, -0.2, 0.0])
        view = look_at(eye, offset + np.array([0.0, 0.0, -10.0]), up=(0.0, 1.0, 0.0))
        proj = perspective(-0.8, 0.8, -0.8, 0.8, 0.05)
        pipe.render([EyeView(view, proj, None) for _ in range(2)], [NodeDraw(1), NodeDraw(2)])
        return [pipe.read_eye(e) for e in (0, 1)]
    finally:
        pipe.release()


@pytest.mark.parametrize("technique", [{}, {"paraboloids": True, "edl": True, "point_size_px": 6.0}])
def test_the_same_scene_renders_the_same_pixels_at_any_offset(gl_ctx, technique):
    base = _render_at_offset(gl_ctx, np.zeros(3), **technique)
    assert covered(base[0]).mean() > 0.2
    for offset in (1e5, 1e6, 1e7, 1e8):
        got = _render_at_offset(gl_ctx, np.array([offset, -offset, offset / 100]), **technique)
        for a, b in zip(base, got):
            np.testing.assert_array_equal(a, b, err_msg=f"offset {offset:g}")
