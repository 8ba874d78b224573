import numpy as np
import pytest

from protocol.camera import projection_from_tangents as perspective
from services.lod.frustum import box_outside, frame_params, planes_from_clip
from services.lod.synthetic import look_view, stereo_eyes, terrain_nodes
from services.lod.types import CloudView, Eye
from tests.services.lod.reference import corners, outside_eye


def _random_boxes(rng, n, spread=60.0):
    c = rng.uniform(-spread, spread, (n, 3))
    h = rng.uniform(0.0, 8.0, (n, 3)) * (rng.random((n, 3)) > 0.1)  # some degenerate axes
    return c - h, c + h


@pytest.mark.parametrize(
    "depth_range,reverse", [("neg_one_to_one", False), ("zero_to_one", False), ("zero_to_one", True)]
)
def test_plane_test_equals_corner_test(depth_range, reverse):
    rng = np.random.default_rng(1)
    view = look_view((3.0, -2.0, 1.5), 35.0, -12.0)
    proj = perspective((-1.2, 1.0, -0.9, 1.1), 0.1, 80.0, depth_range, reverse)
    eye = Eye(view, proj, (800, 600), depth_range)
    bmin, bmax = _random_boxes(rng, 4000)

    class Nodes:  # the reference only needs the boxes
        bbox_min, bbox_max = bmin, bmax

    ref = outside_eye(Nodes, np.eye(4), eye)
    planes = planes_from_clip(proj @ view, depth_range)
    got = box_outside(planes, (bmin + bmax) / 2, (bmax - bmin) / 2)
    assert 0.2 < ref.mean() < 0.95  # the sample has both kinds
    assert np.array_equal(got, ref)


def test_reverse_z_infinite_far_keeps_far_boxes_and_drops_behind():
    view = look_view((0, 0, 0), 0.0, 0.0)  # looking along +x
    proj = perspective((-1, 1, -1, 1), 0.1, None, "zero_to_one", reverse_z=True)
    planes = planes_from_clip(proj @ view, "zero_to_one")
    far = box_outside(planes, np.array([[1e6, 0, 0]]), np.array([[1.0, 1.0, 1.0]]))
    behind = box_outside(planes, np.array([[-5.0, 0, 0]]), np.array([[1.0, 1.0, 1.0]]))
    assert not far[0] and behind[0]


def test_points_inside_frustum_pass_all_planes():
    rng = np.random.default_rng(2)
    view = look_view((1, 2, 3), 10, 5)
    proj = perspective((-1, 1, -0.8, 0.8), 0.5, 100.0)
    planes = planes_from_clip(proj @ view)
    p = rng.uniform(-100, 100, (5000, 3))
    clip = np.c_[p, np.ones(len(p))] @ (proj @ view).T
    inside = np.all(np.abs(clip[:, :3]) <= clip[:, 3:4], axis=1)
    s = p @ planes[:, :3].T + planes[:, 3]
    assert inside.sum() > 50
    assert np.array_equal(np.all(s >= 0, axis=1), inside)
    assert np.allclose(np.linalg.norm(planes[:, :3], axis=1), 1.0)


def test_frame_params_are_relative_to_the_eyes_at_utm_scale():
    off = np.array([5.0e6, 5.0e6, 100.0])
    eyes = stereo_eyes(off + [1.0, 2.0, 3.0], 20.0, -5.0)
    fp = frame_params((CloudView("a", terrain_nodes(7)),), eyes)
    assert np.allclose(fp.ref[0], off + [1.0, 2.0, 3.0], atol=1e-6)
    assert np.allclose(np.linalg.norm(fp.eye_rel[0], axis=1), 0.032, atol=1e-9)
    assert np.all(np.abs(fp.planes[0, :, :4, 3]) < 0.04)  # side planes pass within half an IPD of ref
    assert np.allclose(fp.scale, 1.0)


def test_corner_helper_enumerates_eight_distinct_corners():
    c = corners(np.array([[0.0, 0, 0]]), np.array([[1.0, 2, 3]]))[0]
    assert len({tuple(x) for x in c}) == 8


def test_compiled_frame_params_match_the_numpy_reference(rng):
    from services.lod.frustum import frame_params_numpy

    for k in range(6):
        m = np.eye(4)
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        m[:3, :3] = q * rng.uniform(0.1, 10, 3) if k % 2 else q * rng.uniform(0.1, 10)
        m[:3, 3] = rng.uniform(-5e6, 5e6, 3) if k > 2 else rng.uniform(-100, 100, 3)
        clouds = tuple(CloudView(i, terrain_nodes(3), m if i else np.eye(4)) for i in range(2))
        eyes = stereo_eyes(
            m[:3, 3] + rng.uniform(-50, 50, 3),
            rng.uniform(0, 360),
            rng.uniform(-60, 60),
            depth_range=("neg_one_to_one", "zero_to_one")[k % 2],
            reverse_z=bool(k % 2),
            far=None if k == 5 else 1000.0,
        )
        a, b = frame_params(clouds, eyes), frame_params_numpy(clouds, eyes)
        for f in ("ref", "eye_rel", "lin", "scale", "focal_px"):
            np.testing.assert_allclose(
                getattr(a, f), getattr(b, f), rtol=1e-9, atol=1e-9 * (1 + np.abs(getattr(b, f)).max())
            )
        np.testing.assert_allclose(a.planes, b.planes, rtol=1e-7, atol=1e-7)


def test_non_affine_view_or_model_is_refused():
    with pytest.raises(ValueError):
        CloudView("a", terrain_nodes(3), perspective((-1, 1, -1, 1), 0.1, 10.0))
    with pytest.raises(ValueError):
        Eye(np.zeros((4, 4)), np.eye(4), (10, 10))
