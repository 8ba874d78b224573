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
