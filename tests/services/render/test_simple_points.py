"""The simple point pass (real EGL on llvmpipe): points land where the float64 maths says, the
hidden-area mask hides the corners, colour layouts decode, eviction frees the node."""

import numpy as np
import pytest

from protocol.point_layout import SlotLayout, pack_attribute
from services.render.hmd.optics import VIVE, eye_offset, head_matrix, hidden_area_mesh, projection
from services.render.point_renderer import EyeView, NodeDraw
from services.render.service import make_renderer

moderngl = pytest.importorskip("moderngl")


@pytest.fixture(scope="module")
def ctx():
    try:
        return moderngl.create_standalone_context(backend="egl", require=450)
    except Exception as exc:  # pragma: no cover - no EGL here
        pytest.skip(f"no EGL: {exc}")


def slot_bytes(pos: np.ndarray, layout: str, cols: dict) -> bytearray:
    sl = SlotLayout(layout, len(pos))
    buf = bytearray(sl.nbytes)
    p, a = sl.views(buf)
    p[...] = pos
    if a is not None:
        a[...] = pack_attribute(layout, cols, rgb_bits=8)
    return buf


def eyes_looking_at(target, mesh=True):
    head = head_matrix(np.asarray(target) + [0, -10, 0], 0.0, 0.0)
    return [
        EyeView(
            np.linalg.inv(head @ eye_offset(e, VIVE.ipd)),
            projection(VIVE.tangents[e]),
            hidden_area_mesh(VIVE.tangents[e], VIVE.visible_tan) if mesh else None,
        )
        for e in (0, 1)
    ]


def test_a_red_point_lands_on_the_projected_pixel_at_utm_scale(ctx):
    pipe = make_renderer(ctx, (108, 120), {}, 10**6, which="simple")
    assert pipe.name == "simple_points"
    origin = np.array([2_600_000.0, 1_200_000.0, 450.0])  # Swiss LV95-sized coordinates
    pos = np.zeros((1, 3), np.float32)
    cols = {"red": np.array([255]), "green": np.array([0]), "blue": np.array([0])}
    assert pipe.upload(7, "rgba8", 1, slot_bytes(pos, "rgba8", cols), origin, np.eye(4), 0, "rgb")
    eyes = eyes_looking_at(origin)
    pipe.render(eyes, [NodeDraw(7, 5.0)])
    for e in (0, 1):
        img = pipe.read_eye(e)
        clip = eyes[e].proj @ eyes[e].view @ np.r_[origin, 1.0]
        x = (clip[0] / clip[3] + 1) / 2 * 108
        y = (1 - clip[1] / clip[3]) / 2 * 120
        ys, xs = np.nonzero((img[..., 0] > 200) & (img[..., 1] < 50))
        assert len(xs) and abs(xs.mean() - x) < 1.5 and abs(ys.mean() - y) < 1.5
    pipe.evict(7)
    assert pipe.points == 0


def test_hidden_mesh_masks_corners_and_layouts_decode(ctx):
    pipe = make_renderer(ctx, (64, 64), {"hidden_mesh": True}, 10**6, which="simple")
    g = np.linspace(-20, 20, 201, dtype=np.float32)
    xx, zz = np.meshgrid(g, g)
    pos = np.stack([xx.ravel(), np.zeros(xx.size, np.float32), zz.ravel()], 1)  # a wall filling the view
    n = len(pos)
    cls = {"classification": np.full(n, 6)}
    assert pipe.upload(1, "u8", n, slot_bytes(pos, "u8", cls), [0, 0, 0], np.eye(4), 0, "classification")
    pipe.render(eyes_looking_at([0, 0, 0]), [NodeDraw(1, 3.0)])
    img = pipe.read_eye(0)
    centre = img[28:36, 28:36, :3].reshape(-1, 3)
    assert np.all(np.abs(centre.astype(int) - [204, 76, 64]).max(axis=1) < 8)  # class 6 = building red
    assert img[0, 0, :3].max() == 0 and img[63, 63, :3].max() == 0  # corners masked
    pipe.configure({"hidden_mesh": False})
    pipe.render(eyes_looking_at([0, 0, 0]), [NodeDraw(1, 3.0)])
    assert pipe.read_eye(0)[0, 0, 0] > 150


def test_the_pipeline_option_names_the_renderer(ctx):
    """auto: the multi-pass pipeline, simple: this pass; anything else is refused, not replaced."""
    pipe = make_renderer(ctx, (16, 16), {}, 10**4, which="auto")
    assert pipe.name == "pipeline"
    pipe.release()
    with pytest.raises(ValueError, match="auto or simple"):
        make_renderer(ctx, (16, 16), {}, 10**4, which="fallback")


@pytest.mark.parametrize("which", ["simple", "auto"])
def test_a_node_drawn_in_part_draws_its_first_points(ctx, which):
    """``NodeDraws.counts``: the budget's remainder draws a node's first points, in both renderers
    (the multi-pass pipeline through its indirect commands)."""
    from services.render.point_renderer import NodeDraws

    pipe = make_renderer(ctx, (108, 120), {}, 10**6, which=which)
    origin = np.array([2_600_000.0, 1_200_000.0, 450.0])
    pos = np.c_[np.linspace(-0.6, 0.6, 4), np.zeros(4), np.zeros(4)].astype(np.float32)  # a row, left to right
    cols = {"red": np.full(4, 255), "green": np.zeros(4, int), "blue": np.zeros(4, int)}
    assert pipe.upload(7, "rgba8", 4, slot_bytes(pos, "rgba8", cols), origin, np.eye(4), 0, "rgb")
    eyes = eyes_looking_at(origin, mesh=False)

    def red_columns(counts):
        stats = pipe.render(eyes, NodeDraws(np.array([7]), np.array([3.0], np.float32), counts))
        img = pipe.read_eye(0)
        xs = np.nonzero(((img[..., 0] > 150) & (img[..., 1] < 80)).any(axis=0))[0]
        return stats["points"], xs

    all_pts, all_x = red_columns(None)
    two_pts, two_x = red_columns(np.array([2]))
    assert (all_pts, two_pts) == (4, 2)
    assert len(two_x) and two_x.max() < all_x.max() and two_x.min() == all_x.min()  # the left two only
