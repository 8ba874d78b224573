"""The desktop's mono view through the pipeline: one eye, an image one eye wide, every
technique as in stereo, a resize, and the heads-up display in the image's top left corner."""

import numpy as np
import pytest

from services.render.pipeline import PointPipeline
from services.render.point_renderer import NodeDraws
from tests.services.render.pipeline.conftest import add_plane, base_config, eyes

EYE = (160, 100)


@pytest.mark.parametrize(
    "techniques",
    [
        {},
        {"edl": True},
        {"edl": True, "ssao": True, "fill": True, "blur": True},
        {"msaa": 4},
        {"point_path": "compute"},
    ],
    ids=["plain", "edl", "post-chain", "msaa", "compute"],
)
def test_a_mono_view_is_the_left_eye_of_the_same_stereo_view(gl_ctx, techniques):
    cfg = base_config(**techniques)
    mono = PointPipeline(gl_ctx, EYE, cfg, 100_000, eyes=1)
    stereo = PointPipeline(gl_ctx, EYE, cfg, 100_000)
    try:
        for p in (mono, stereo):
            add_plane(p, 1, (200, 40, 40), z=-10.0, size=8.0)
            add_plane(p, 2, (40, 200, 40), z=-14.0, size=30.0)
        draws = NodeDraws(np.array([1, 2], np.int64), np.array([3.0, 3.0], np.float32))
        one = mono.render(eyes(n=1), draws)
        two = stereo.render(eyes(n=2), draws)
        assert mono.gbuf.size == EYE and stereo.gbuf.size == (2 * EYE[0], EYE[1])
        assert one["points"] == two["points"] > 0
        img = mono.read_eye(0)
        assert img.shape == (EYE[1], EYE[0], 4) and len(np.unique(img.reshape(-1, 4), axis=0)) >= 2  # both planes
        assert np.array_equal(img, stereo.read_eye(0))
        assert np.array_equal(mono.read_depth(0), stereo.read_depth(0))
    finally:
        mono.release()
        stereo.release()


def test_resize_draws_at_the_new_size_and_a_two_eye_frame_reallocates(gl_ctx):
    pipe = PointPipeline(gl_ctx, EYE, base_config(edl=True), 100_000, eyes=1)
    try:
        add_plane(pipe, 1, (200, 40, 40), z=-10.0, size=8.0)
        draws = NodeDraws(np.array([1], np.int64), np.array([3.0], np.float32))
        pipe.resize((240, 90))
        pipe.render(eyes(n=1), draws)
        assert pipe.read_eye(0).shape == (90, 240, 4) and pipe.eye_texture(0).size == (240, 90)
        pipe.render(eyes(n=2), draws)  # a stereo frame after all: two eye images again
        assert pipe.gbuf.size == (480, 90) and pipe.read_eye(1).shape == (90, 240, 4)
    finally:
        pipe.release()


def test_the_hud_is_text_in_the_top_left_corner_and_goes_with_no_lines(gl_ctx):
    size = (320, 200)
    pipe = PointPipeline(gl_ctx, size, base_config(), 10_000, eyes=1)
    try:
        empty = NodeDraws(np.zeros(0, np.int64), np.zeros(0, np.float32))
        pipe.render(eyes(n=1), empty)
        bare = pipe.read_eye(0).copy()
        pipe.set_hud(["90 fps  320x200", "1,234,567 points drawn", "unit: ft"])
        pipe.render(eyes(n=1), empty)
        img = pipe.read_eye(0)
        changed = np.any(img != bare, axis=2)
        ys, xs = np.nonzero(changed)
        assert len(ys) > 200
        assert xs.min() >= 8 and ys.min() >= 8  # the margin
        assert ys.max() < 80 and xs.max() < 220  # three short lines, top left
        bright = (img[:, :, :3].astype(int).sum(axis=2) > 600).sum()
        assert bright > 100  # white text on its dark backdrop
        pipe.set_hud([])
        pipe.render(eyes(n=1), empty)
        assert np.array_equal(pipe.read_eye(0), bare)
    finally:
        pipe.release()
