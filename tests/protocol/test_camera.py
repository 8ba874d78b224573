"""One near plane: what lod culls with (the HMD's projection) is what render clips with."""

from __future__ import annotations

import numpy as np
import pytest

from protocol.camera import EYE_NEAR
from services.lod.frustum import planes_from_clip
from services.render.hmd.optics import VIVE, projection
from services.render.pipeline.views import near_of, perspective


def _lod_keeps(proj: np.ndarray, point_eye: np.ndarray) -> bool:
    planes = planes_from_clip(proj, "neg_one_to_one")
    return bool(np.all(planes[:, :3] @ point_eye + planes[:, 3] >= 0.0))


def _render_draws(proj: np.ndarray, point_eye: np.ndarray) -> bool:
    clip = proj @ np.append(point_eye, 1.0)
    depth = clip[2] / clip[3]  # reverse-Z: near -> 1, infinity -> 0
    return bool(clip[3] > 0 and 0.0 <= depth <= 1.0)


@pytest.mark.parametrize("distance", [0.02, 0.049, 0.051, 0.07, 0.099, 0.2, 10.0, 1e5])
def test_lod_and_render_agree_on_every_distance_before_the_eye(distance):
    tangents = VIVE.tangents[0]
    point = np.array([0.0, 0.0, -distance])  # straight ahead, in eye space
    sent_to_lod, drawn_with = projection(tangents), perspective(*tangents, EYE_NEAR)
    assert _lod_keeps(sent_to_lod, point) == _render_draws(drawn_with, point) == (distance >= EYE_NEAR)


def test_the_near_plane_is_one_constant():
    tangents = VIVE.tangents[1]
    p = projection(tangents)
    assert -p[2, 3] / (1.0 - p[2, 2]) == pytest.approx(EYE_NEAR, rel=1e-9)  # OpenGL: near = d / (c - 1)
    assert near_of(perspective(*tangents, EYE_NEAR)) == EYE_NEAR
