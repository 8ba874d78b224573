"""The measuring overlay, rendered for real on llvmpipe at UTM-scale coordinates (~5e6 m):
markers land on the projected pixel of a known world point, a line joins two markers, nearer
points hide a marker, ``overlay`` off gives the image without one."""

import numpy as np
import pytest

from services.render.pipeline import PointPipeline, perspective
from services.render.pipeline.overlay import (
    HIDDEN_ALPHA,
    LINE_COLORS,
    MARKER_COLOR,
    MARKER_PX,
    POINTER_COLOR,
    OverlayPass,
)
from services.render.pipeline.programs import options_from
from services.render.point_renderer import EyeView, NodeDraw

from .conftest import EYE, base_config, grid, rgba, slot_bytes

E = np.array([637148.25, 5_012_345.5, 121.75])  # the eye, UTM-sized (float32 would lose ~0.5 m)


def view_at(e):
    v = np.eye(4)
    v[:3, 3] = -np.asarray(e, np.float64)  # looks down -z, x right, y up
    return v


def utm_eyes():
    proj = perspective(-1.0, 1.0, -1.0, 1.0, 0.1)
    return [EyeView(view_at(E), proj, None) for _ in range(2)]


def pixel(rel):
    """Row (from the top), column of an eye-space point at (x, y, -d) for the eyes above."""
    x, y, z = rel
    col = (x / -z * 0.5 + 0.5) * EYE[0]
    row_up = (y / -z * 0.5 + 0.5) * EYE[1]
    return int(EYE[1] - 1 - np.floor(row_up)), int(np.floor(col))


@pytest.fixture
def make(gl_ctx):
    made = []

    def make(**cfg):
        p = PointPipeline(gl_ctx, EYE, base_config(**cfg), capacity_points=100_000)
        made.append(p)
        pos = grid(120, 120, 20.0, 20.0)  # a red plane 10 m below the eye
        ok = p.upload(
            1,
            "rgba8",
            len(pos),
            slot_bytes("rgba8", pos, rgba(len(pos), (255, 0, 0))),
            E + [0.0, 0.0, -10.0],
            np.eye(4),
            0,
            "rgb",
        )
        assert ok
        return p

    yield make
    for p in made:
        p.release()


A, B = np.array([1.5, -2.0, -10.0]), np.array([-2.0, 2.5, -10.0])


def is_color(img, rc, color, tol=2):
    return bool((np.abs(img[rc[0], rc[1], :3].astype(int) - color) <= tol).all())


def test_markers_at_the_projected_pixel_and_a_line_between(make):
    p = make()
    p.set_overlay([E + A, E + B], [(0, 1)])
    p.render(utm_eyes(), [NodeDraw(1)])
    for e in (0, 1):  # both eyes
        img = p.read_eye(e)
        ra, rb = pixel(A), pixel(B)
        assert is_color(img, ra, MARKER_COLOR) and is_color(img, rb, MARKER_COLOR)
        magenta = np.abs(img[..., :3].astype(int) - MARKER_COLOR).max(-1) <= 2
        rows, cols = np.nonzero(magenta)
        # fixed pixel size: each disc is about MARKER_PX across, centred on its point
        near_a = np.hypot(rows - ra[0], cols - ra[1]) <= MARKER_PX
        assert (
            near_a.sum() > 0.4 * MARKER_PX**2
            and (np.hypot(rows[~near_a] - rb[0], cols[~near_a] - rb[1]) <= MARKER_PX).all()
        )
        assert abs(rows[near_a].mean() - ra[0]) <= 1.0 and abs(cols[near_a].mean() - ra[1]) <= 1.0
        line = np.abs(img[..., :3].astype(int) - LINE_COLORS[0]).max(-1) <= 2
        lr, lc = np.nonzero(line)
        assert len(lr) > 10
        # every line pixel lies on the segment between the two markers (within 1.5 px)
        a, b = np.array(ra, float), np.array(rb, float)
        d = b - a
        q = np.c_[lr, lc] - a
        t = q @ d / (d @ d)
        assert ((t > -0.05) & (t < 1.05)).all()
        dist = np.abs(q[:, 0] * d[1] - q[:, 1] * d[0]) / np.linalg.norm(d)
        assert dist.max() <= 1.5
        assert t.min() < 0.35 and t.max() > 0.65  # it spans the gap between the discs


def test_nearer_points_hide_a_marker_its_own_point_does_not(make):
    p = make()
    behind = np.array([0.5, 0.5, -20.0])  # under the plane
    p.set_overlay([E + A, E + behind])
    p.render(utm_eyes(), [NodeDraw(1)])
    img = p.read_eye(0)
    assert is_color(img, pixel(A), MARKER_COLOR)
    assert is_color(img, pixel(behind), (255, 0, 0))  # the plane stays in front


def test_overlay_off_is_the_image_without_one(make):
    plain = make()
    plain.render(utm_eyes(), [NodeDraw(1)])
    off = make(overlay=False)
    off.set_overlay([E + A, E + B], [(0, 1)])
    off.render(utm_eyes(), [NodeDraw(1)])
    on = make(edl=True)
    on.set_overlay([E + A, E + B], [(0, 1)])
    on.render(utm_eyes(), [NodeDraw(1)])
    for e in (0, 1):
        assert np.array_equal(off.read_eye(e), plain.read_eye(e))
    # switching at runtime: on again draws it, off again removes it
    off.configure(base_config(overlay=True))
    off.render(utm_eyes(), [NodeDraw(1)])
    assert is_color(off.read_eye(0), pixel(A), MARKER_COLOR)
    off.configure(base_config(overlay="off"))
    off.render(utm_eyes(), [NodeDraw(1)])
    assert np.array_equal(off.read_eye(0), plain.read_eye(0))
    assert is_color(on.read_eye(1), pixel(B), MARKER_COLOR)  # drawn after EDL, not darkened


def test_eye_space_is_formed_in_float64(gl_ctx):
    from services.render.pipeline.programs import ProgramCache

    ov = OverlayPass(gl_ctx, ProgramCache(gl_ctx))
    try:
        w = E + np.array([[0.001, -0.002, -3.0], [12.5, 0.25, -40.0]])
        ov.set(w, [(0, 1)])
        v = ov.vertices(view_at(E))
        exact = (w - E).astype(np.float32)
        assert np.array_equal(v[:2, :3], exact)  # markers, to the last float32 bit
        assert np.array_equal(v[2:, :3], exact)  # the line's two ends
        assert (w.astype(np.float32) - E.astype(np.float32) != exact).any()  # what float32 would do
        with pytest.raises(ValueError):
            ov.set(w, [(0, 2)])
    finally:
        ov.release()


def test_overlay_option_defaults_on():
    assert options_from({}).overlay is True
    assert options_from({"overlay": False}).overlay is False
    assert options_from({"overlay": "on"}).overlay is True


@pytest.mark.parametrize(
    "cfg",
    [
        dict(msaa=4),
        dict(single_pass_stereo=True),
        dict(point_path="compute"),
        dict(fill=True, blur=True, edl=True, ssao=True),
    ],
    ids=["msaa", "single_pass_stereo", "compute", "post_chain"],
)
def test_every_path_draws_it(make, cfg):
    p = make(**cfg)
    p.set_overlay([E + A, E + B], [(0, 1)])
    p.render(utm_eyes(), [NodeDraw(1)])
    for e in (0, 1):
        img = p.read_eye(e)
        assert is_color(img, pixel(A), MARKER_COLOR) and is_color(img, pixel(B), MARKER_COLOR)
        assert (np.abs(img[..., :3].astype(int) - LINE_COLORS[0]).max(-1) <= 2).sum() > 10


def test_an_empty_overlay_draws_nothing(make):
    plain, cleared = make(), make()
    plain.render(utm_eyes(), [NodeDraw(1)])
    cleared.set_overlay([E + A], [])
    cleared.set_overlay(np.zeros((0, 3)), [])
    cleared.render(utm_eyes(), [NodeDraw(1)])
    assert np.array_equal(plain.read_eye(0), cleared.read_eye(0))


def test_a_controller_pointer_is_solid_until_it_passes_behind_the_data(make):
    plain, p = make(), make()
    origin = np.array([0.3, -0.4, -1.0])  # a hand below and in front of the eyes
    direction = np.array([0.0, 0.25, -1.0])  # down into the plane 10 m below the eyes
    p.set_pointers([(E + origin, direction), (E, [np.nan, 0, 0]), (E, [0.0, 0.0, 0.0])])  # bad ones: left out
    assert len(p.overlay.pointers) == 1
    p.render(utm_eyes(), [NodeDraw(1)])
    plain.render(utm_eyes(), [NodeDraw(1)])
    img = p.read_eye(0)
    solid = np.abs(img[..., :3].astype(int) - POINTER_COLOR).max(-1) <= 2
    faint_rgb = HIDDEN_ALPHA * np.asarray(POINTER_COLOR) + (1 - HIDDEN_ALPHA) * np.array([255, 0, 0])
    faint = np.abs(img[..., :3].astype(int) - faint_rgb).max(-1) <= 4
    assert solid.sum() > 10 and faint.sum() > 3
    hit = origin + direction * (9.0 / 1.0)  # where it meets the plane (z = -10)
    # solid pixels lie between the hand and the hit, faint ones beyond it (towards the far end)
    a, h = np.array(pixel(origin), float), np.array(pixel(hit), float)
    d = h - a

    def t_of(mask):
        rows, cols = np.nonzero(mask)
        q = np.c_[rows, cols] - a
        assert (np.abs(q[:, 0] * d[1] - q[:, 1] * d[0]) / np.linalg.norm(d)).max() <= 1.5  # on the ray's image
        return q @ d / (d @ d)

    assert t_of(solid).max() <= 1.1 and t_of(faint).min() >= 0.9
    p.set_pointers([])  # controllers gone: the image without a pointer
    p.render(utm_eyes(), [NodeDraw(1)])
    assert np.array_equal(p.read_eye(0), plain.read_eye(0))
