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


def _render_scaled(gl_ctx, scale: float) -> list[np.ndarray]:
    """Two point planes 100 m and 102 m ahead, the cloud scaled by ``scale`` through its model
    matrix and seen from ``scale`` times the eye position: what the unscaled view shows."""
    from services.render.pipeline import look_at, perspective

    model = np.diag([scale, scale, scale, 1.0])
    pipe = PointPipeline(gl_ctx, (128, 128), base_config(point_size_px=4.0), capacity_points=20_000)
    try:
        rng = np.random.default_rng(8)
        for key, (z, color) in enumerate([(-100.0, (255, 0, 0)), (-102.0, (0, 0, 255))], start=1):
            pos = np.c_[rng.uniform(-40, 40, (6000, 2)), np.zeros(6000)].astype(np.float32)
            pipe.upload(
                key, "rgba8", len(pos), slot_bytes("rgba8", pos, rgba(len(pos), color)), [0.0, 0.0, z], model, 0, "rgb"
            )
        view = look_at(np.array([3.0, -2.0, 0.0]) * scale, np.array([0.0, 0.0, -100.0]) * scale, up=(0.0, 1.0, 0.0))
        proj = perspective(-0.8, 0.8, -0.8, 0.8, 0.05)  # the HMD's near plane, whatever the scale
        pipe.render([EyeView(view, proj, None) for _ in range(2)], [NodeDraw(1), NodeDraw(2)])
        return [pipe.read_eye(e) for e in (0, 1)]
    finally:
        pipe.release()


@pytest.mark.parametrize("scale", [1e-3, 1e3])
def test_a_scaled_cloud_seen_from_a_scaled_distance_renders_the_unscaled_image(gl_ctx, scale):
    base = _render_scaled(gl_ctx, 1.0)
    assert covered(base[0]).mean() > 0.1
    for a, b in zip(base, _render_scaled(gl_ctx, scale)):
        differ = (a != b).any(axis=-1)
        assert differ.mean() <= 0.002, f"{differ.sum()} of {differ.size} pixels differ at scale {scale:g}"


def _degenerate(case: str) -> np.ndarray:
    rng = np.random.default_rng(4)
    if case == "line":
        t = rng.integers(0, 1_000_000, 20_000)
        return np.stack([t, 2 * t, np.zeros_like(t)], axis=1)
    if case == "plane":
        return np.c_[rng.integers(0, 100_000, (20_000, 2)), np.zeros(20_000, int)]
    dense = rng.integers(0, 100, (19_000, 3))  # 19,000 points in a 1 m cube
    sparse = np.c_[rng.integers(1_000_000, 2_000_000, (1000, 2)), np.zeros(1000, int)]  # 10-20 km away
    return np.r_[dense, sparse]


@pytest.mark.parametrize("case", ["line", "plane", "cluster_10km"])
def test_degenerate_clouds_are_drawn_from_the_start_pose(gl_ctx, tmp_path, case):
    """Built by the real build, read by the loader's write_node, drawn from the start pose the
    simulated HMD picks for their box: their points are in the first frame. The cluster's nodes
    are drawn red, the sparse ones green, and both show (the cluster also from 3 m)."""
    pytest.importorskip("laspy")
    from protocol.dataset import open_dataset
    from protocol.point_layout import SlotLayout
    from services.loader.build import build_dataset
    from services.loader.service import write_node
    from services.render.pipeline import look_at, perspective
    from tests.services.loader.las_fixtures import write_las

    las = write_las(tmp_path / f"{case}.las", _degenerate(case), scale=(0.01,) * 3)
    build_dataset([str(las)], str(tmp_path / f"{case}.pcvr"), leaf_size=2000)
    with open_dataset(tmp_path / f"{case}.pcvr") as ds:
        hmd = SimulatedHMD(scale=0.1, scene={"bbox_min": list(ds.meta.bbox_min), "bbox_max": list(ds.meta.bbox_max)})
        pipe = PointPipeline(gl_ctx, hmd.size, base_config(point_size_px=3.0), capacity_points=ds.meta.point_count + 16)
        try:
            extent = ds.nodes.bbox_max - ds.nodes.bbox_min
            for node in np.flatnonzero(ds.nodes.own_count > 0):
                buf = bytearray(SlotLayout("rgba8", int(ds.nodes.own_count[node])).nbytes)
                count, layout, origin, _ = write_node(ds, int(node), "rgb", memoryview(buf))
                _, attr = SlotLayout(layout, count).views(buf)
                attr[:] = (255, 0, 0, 255) if extent[node].max() < 2.0 else (0, 255, 0, 255)
                assert pipe.upload(int(node) + 1, layout, count, buf, origin, np.eye(4), 0, "rgb")
            keys = [NodeDraw(int(n) + 1) for n in np.flatnonzero(ds.nodes.own_count > 0)]
            head = hmd.wait_poses().head
            views, projs, tans = eye_views(hmd, head)
            pipe.render([EyeView(views[e], pipe.eye_projection(tans[e], projs[e]), None) for e in (0, 1)], keys)
            img = pipe.read_eye(0)[..., :3].astype(int)
            red = (img[..., 0] > 200) & (img[..., 1] < 60)
            green = (img[..., 1] > 200) & (img[..., 0] < 60)
            if case == "cluster_10km":
                assert red.any() and green.sum() > 50, f"cluster drawn: {red.sum()} px, sparse: {green.sum()} px"
                centre = np.asarray(ds.meta.bbox_min) + 0.5
                view = look_at(centre + [2.0, -2.0, 1.0], centre, up=(0.0, 0.0, 1.0))
                pipe.render([EyeView(view, perspective(-1.0, 1.0, -1.0, 1.0, 0.05), None)] * 2, keys)
                close = pipe.read_eye(0)[..., :3].astype(int)
                near_red = (close[..., 0] > 200) & (close[..., 1] < 60)
                assert near_red.mean() > 0.02, f"the cluster from 3 m covers {100 * near_red.mean():.1f}%"
            else:
                rows, cols = np.nonzero(green)
                assert green.sum() > 60, f"{green.sum()} px of the {case} drawn"
                span = max(np.ptp(rows) / img.shape[0], np.ptp(cols) / img.shape[1])
                assert span > 0.2, f"the {case} spans {100 * span:.0f}% of the view"
        finally:
            pipe.release()
