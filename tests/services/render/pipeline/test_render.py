"""Real renders on llvmpipe (128x128 per eye), read back: each technique does what the paper says."""

import numpy as np
import pytest

from services.render.pipeline import PointPipeline, hidden_area_ring
from services.render.pipeline.colors import BACKGROUND, MASK_COLOR
from services.render.pipeline.gl import GL_DEPTH_COMPONENT32F, GL_ZERO_TO_ONE, clip_depth_mode, internal_format
from services.render.point_renderer import NodeDraw

from .conftest import EYE, add_plane, base_config, eyes, grid, rgba, slot_bytes


@pytest.fixture
def make(gl_ctx):
    made = []

    def make(**cfg):
        p = PointPipeline(gl_ctx, EYE, base_config(**cfg), capacity_points=400_000)
        made.append(p)
        return p

    yield make
    for p in made:
        p.release()


def covered(img):
    """Pixels a point drew: neither the opaque background colour nor the black hidden-area mask."""
    rgb = img[..., :3].astype(int)
    return (np.abs(rgb - BACKGROUND).max(axis=-1) > 2) & (rgb.max(axis=-1) > 0)


def test_background_is_opaque_and_the_mask_black(make):
    p = make(hidden_mesh=True, edl=True)
    add_plane(p, 1, size=2.0, n=40)  # a small square in the middle
    p.render(eyes(hidden=hidden_area_ring(0.8, 48)), [NodeDraw(1)])
    for e in (0, 1):
        img = p.read_eye(e)
        assert (img[..., 3] == 255).all()  # no transparent pixel (PNGs read white)
        assert tuple(img[64, 20, :3]) == BACKGROUND  # sky between the mask and the square
        assert tuple(img[0, 0, :3]) == MASK_COLOR == (0, 0, 0)  # hidden area
        assert (img[64, 64, :3] == (255, 0, 0)).all()


def test_reverse_z_float_depth(make):
    p = make()
    add_plane(p, 1, z=-10.0)
    p.render(eyes(near=0.1), [NodeDraw(1)])
    assert clip_depth_mode() == GL_ZERO_TO_ONE
    assert internal_format(p.gbuf.depth) == GL_DEPTH_COMPONENT32F
    d = p.read_depth(0)
    assert d[64, 64] == pytest.approx(0.1 / 10.0, rel=1e-5)  # depth = near / distance
    assert d[0, 0] == 0.0  # cleared to 0 = infinitely far
    assert (p.read_eye(0)[64, 64, :3] == (255, 0, 0)).all()


def test_hidden_mesh_leaves_masked_pixels_untouched(make):
    ring = hidden_area_ring(0.8, 48)
    p = make(hidden_mesh=True)
    add_plane(p, 1, size=30.0, n=200)  # fills the whole view
    p.render(eyes(hidden=ring), [NodeDraw(1)])
    img = p.read_eye(0)
    yy, xx = np.mgrid[0:128, 0:128]
    r = np.hypot((xx + 0.5) / 64 - 1, (yy + 0.5) / 64 - 1)
    assert not covered(img)[r > 0.84].any()  # masked: black, no point drawn
    assert (img[r > 0.84][:, :3] == 0).all()
    assert covered(img)[r < 0.75].mean() > 0.99
    assert (p.read_depth(1)[r > 0.84] == 1.0).all()  # the mask sits at the closest depth
    p.configure(base_config(hidden_mesh=False))
    p.render(eyes(hidden=ring), [NodeDraw(1)])
    assert covered(p.read_eye(0))[r > 0.84].mean() > 0.99  # off: the same pixels are drawn


def _stack(p, colors=((255, 0, 0), (0, 255, 0), (0, 0, 255))):
    """Overlapping planes at 10, 20, 30 m, offset so each is partly visible."""
    keys = []
    for i, c in enumerate(colors):
        add_plane(p, 10 + i, color=c, z=-10.0 * (i + 1), size=12.0 * (i + 1), n=110, origin_xy=(3.0 * i, 2.0 * i))
        keys.append(10 + i)
    return keys


def test_front_to_back_and_unordered_give_the_same_image(make):
    p = make(reverse_painter=True)
    keys = _stack(p)
    p.render(eyes(), [NodeDraw(k) for k in keys])
    ftb = p.read_eye(0)
    p.configure(base_config(reverse_painter=False))
    p.render(eyes(), [NodeDraw(k) for k in reversed(keys)])  # back to front, as given
    unordered = p.read_eye(0)
    assert covered(ftb).mean() > 0.3
    assert len(np.unique(ftb[covered(ftb)][:, :3], axis=0)) == 3
    np.testing.assert_array_equal(ftb, unordered)


def test_single_pass_stereo_matches_two_pass_away_from_the_border(make):
    from services.render.pipeline import look_at

    left = look_at((-0.03, 0, 0), (-0.03, 0, -1), up=(0, 1, 0))
    right = look_at((0.03, 0, 0), (0.03, 0, -1), up=(0, 1, 0))
    base = eyes()
    views = [type(base[0])(left, base[0].proj), type(base[0])(right, base[0].proj)]
    p = make(single_pass_stereo=False, point_size_px=4.0)
    keys = _stack(p)
    p.render(views, [NodeDraw(k) for k in keys])
    two = [p.read_eye(e) for e in (0, 1)]
    p.configure(base_config(single_pass_stereo=True, point_size_px=4.0, stereo_border_shrink=0.5))
    p.render(views, [NodeDraw(k) for k in keys])
    one = [p.read_eye(e) for e in (0, 1)]
    band = 6  # columns next to the middle border
    assert covered(two[0]).mean() > 0.3
    for e, sl in ((0, np.s_[:, : 128 - band]), (1, np.s_[:, band:])):
        diff = (two[e][sl] != one[e][sl]).any(axis=2).mean()
        assert diff < 0.005, f"eye {e}: {diff:.4f} of pixels differ"
    # at the border the points shrank: less coverage in the last columns of the left eye
    assert covered(one[0])[:, -2:].sum() <= covered(two[0])[:, -2:].sum()


def test_fill_lowers_background_inside_a_dense_surface(make):
    rng = np.random.default_rng(3)
    pos = np.c_[rng.uniform(-4, 4, 3000), rng.uniform(-4, 4, 3000), np.zeros(3000)].astype(np.float32)
    ring_of = lambda img: img[34:94, 34:94]  # inside the surface's silhouette

    def render(**cfg):
        p = make(point_size_px=1.0, **cfg)
        p.upload(
            1,
            "rgba8",
            len(pos),
            slot_bytes("rgba8", pos, rgba(len(pos), (200, 200, 200))),
            np.array([0, 0, -8.0]),
            np.eye(4),
            0,
            "rgb",
        )
        p.render(eyes(), [NodeDraw(1)])
        return p.read_eye(0)

    holey = 1 - covered(ring_of(render())).mean()
    filled = 1 - covered(ring_of(render(fill=True, **{"fill.kernel": 5, "fill.min_neighbors": 1}))).mean()
    assert holey > 0.3
    assert filled < 0.5 * holey
    # the silhouette grows by at most the kernel half width
    outside = render(fill=True, **{"fill.kernel": 5, "fill.min_neighbors": 1})
    assert not covered(outside)[:20].any() and not covered(outside)[:, :20].any()


def test_edl_darkens_silhouettes_and_leaves_flat_interiors(make):
    def render(edl):
        p = make(edl=edl, point_size_px=3.0)
        add_plane(p, 1, color=(200, 200, 200), z=-20.0, size=40.0, n=220)  # far wall
        add_plane(p, 2, color=(200, 200, 200), z=-10.0, size=4.0, n=60)  # near square
        p.render(eyes(), [NodeDraw(2), NodeDraw(1)])
        return p.read_eye(0).astype(int), p.read_depth(0)

    (off, depth), (on, _) = render(False), render(True)
    near = depth > 0.0075  # the square at 10 m (far wall: 0.005)
    assert 300 < near.sum() < 1500
    dark = on[..., 0] < 0.5 * off[..., 0]
    # darkened: far-wall pixels right outside the square's silhouette, a ring around it
    from numpy.lib.stride_tricks import sliding_window_view as win

    ring = win(np.pad(near, 2), (5, 5)).any(axis=(2, 3)) & ~near
    assert dark.sum() > 60
    assert (dark <= ring).all()
    flat = ~win(np.pad(near, 3), (7, 7)).any(axis=(2, 3))
    np.testing.assert_array_equal(on[flat], off[flat])  # far interior untouched
    inner = ~win(np.pad(~near, 3), (7, 7)).any(axis=(2, 3))
    assert inner.sum() > 100
    np.testing.assert_array_equal(on[inner], off[inner])  # near interior untouched


def test_edl_keeps_a_grazing_ground_plane_lit(make):
    """A standing viewer's ground (eye 1.7 m up, looking level, 90 deg fov): every pixel's depth
    differs from its neighbours' (a tilted plane, ~0.5-3 % per pixel in distance), with no depth
    discontinuity inside. Potree's per-neighbour sum left this plane 6 % of its brightness (the
    aerial scan went near black); the interior must keep >= 90 % (now ~99.6 %)."""

    def render(edl):
        p = make(edl=edl, point_size_px=3.0)
        xs, zs = np.meshgrid(np.arange(-6.0, 6.0, 0.04), np.arange(-1.5, -14.0, -0.04))
        pos = np.c_[xs.ravel(), np.zeros(xs.size), zs.ravel()].astype(np.float32)
        col = rgba(len(pos), (180, 200, 120))
        assert p.upload(
            1, "rgba8", len(pos), slot_bytes("rgba8", pos, col), np.array([0.0, -1.7, 0.0]), np.eye(4), 0, "rgb"
        )
        p.render(eyes(), [NodeDraw(1)])
        return p.read_eye(0).astype(float), p.read_depth(0)

    (off, depth), (on, _) = render(False), render(True)
    from numpy.lib.stride_tricks import sliding_window_view as win

    ground = depth > 0
    assert 0.2 < ground.mean() < 0.6
    interior = win(np.pad(ground, 3), (7, 7)).all(axis=(2, 3))  # 3 px away from the sky
    assert interior.sum() > 1000
    ratio = on[interior][:, :3].mean() / off[interior][:, :3].mean()
    assert ratio >= 0.9, f"EDL darkened a flat plane to {ratio:.0%}"
    # the far edge against the sky is a silhouette: Potree's dark outline on the background side
    rim = ~ground & win(np.pad(ground, 1), (3, 3)).any(axis=(2, 3))
    assert on[rim][:, :3].mean() < 0.5 * off[rim][:, :3].mean()


@pytest.mark.parametrize("hidden", [False, True])
def test_compute_rasterizer_matches_gl_points_at_1px(make, hidden):
    """point_path compute: depth words by atomic max, then the winner's colour, resolved into the
    g-buffer: the same image and depth as GL_POINTS at 1 px (positions off the pixel borders, where
    the two may round a tie differently), in both eyes, the mask kept, post passes running after."""
    ring = hidden_area_ring(0.8, 48) if hidden else None
    out = {}
    for path in ("gl_points", "compute"):
        p = make(point_size_px=1.0, point_path=path, hidden_mesh=hidden, edl=True)
        add_plane(p, 1, color=(255, 0, 0), z=-10.013, size=10.0071, n=150)
        add_plane(p, 2, color=(0, 255, 0), z=-8.01, size=4.003, n=80, origin_xy=(2.0013, 1.0017))
        stats = p.render(eyes(hidden=ring), [NodeDraw(2, 1.0), NodeDraw(1, 1.0)])
        out[path] = [p.read_eye(e).astype(int) for e in (0, 1)], p.read_depth(0), stats["points"]
    (ga, gd, gn), (ca, cd, cn) = out["gl_points"], out["compute"]
    assert gn == cn == 150 * 150 + 80 * 80
    for e in (0, 1):
        differ = np.abs(ga[e] - ca[e]).max(axis=-1) > 2
        assert differ.mean() < 0.002, f"eye {e}: {differ.mean():.2%} of the pixels differ"
        assert covered(ca[e]).mean() > 0.2
        assert len(np.unique(ca[e][covered(ca[e])][:, :3] // 64, axis=0)) >= 2  # both planes
    np.testing.assert_allclose(cd, gd, rtol=1e-5, atol=0)
    if hidden:
        yy, xx = np.mgrid[0:128, 0:128]
        r = np.hypot((xx + 0.5) / 64 - 1, (yy + 0.5) / 64 - 1)
        assert (ca[0][r > 0.84][:, :3] == 0).all()


def test_edl_ignores_the_hidden_area_mask(make):
    """The mask sits at depth 1.0 (the near plane): EDL must neither darken the points along its
    border (it is no surface in front of them) nor touch the masked pixels."""
    ring = hidden_area_ring(0.8, 48)
    imgs = []
    for edl in (False, True):
        p = make(hidden_mesh=True, edl=edl)
        add_plane(p, 1, color=(200, 200, 200), size=30.0, n=200)  # fills the whole view
        p.render(eyes(hidden=ring), [NodeDraw(1)])
        imgs.append(p.read_eye(0))
    np.testing.assert_array_equal(imgs[0], imgs[1])


def test_paraboloids_change_depth_not_coverage(make):
    def render(par):
        p = make(paraboloids=par, point_size_px=7.0, round_points=True)
        add_plane(p, 1, size=8.0, n=14)  # sparse: individual splats
        notes = p.configure(base_config(paraboloids=par, point_size_px=7.0, round_points=True))
        p.render(eyes(), [NodeDraw(1)])
        return p.read_eye(0), p.read_depth(0), notes

    img0, d0, n0 = render(False)
    img1, d1, n1 = render(True)
    np.testing.assert_array_equal(covered(img0), covered(img1))
    cov = covered(img0)
    assert cov.mean() > 0.1
    assert (d1[cov] <= d0[cov] + 1e-9).all()  # pushed away (smaller in reverse-Z)
    assert (d1[cov] < d0[cov] * 0.9999).mean() > 0.3
    assert any("early depth" in n for n in n1) and not any("paraboloid" in n for n in n0)


def test_msaa_resolves_into_the_gbuffer(make):
    p = make(msaa=4, point_size_px=3.0)
    add_plane(p, 1, z=-10.0)
    p.render(eyes(), [NodeDraw(1)])
    img = p.read_eye(0)
    assert (img[64, 64, :3] == (255, 0, 0)).all()
    edge = img[:, :, 0][covered(img)]
    assert ((edge > 0) & (edge < 255)).any()  # partial coverage blended
    assert p.read_depth(0)[64, 64] == pytest.approx(0.01, rel=1e-4)


def test_blur_smooths_colour_noise(make):
    def render(blur):
        p = make(blur=blur, point_size_px=2.0)
        pos = grid(64, 64, 6.4, 6.4)
        rng = np.random.default_rng(5)
        col = rgba(len(pos), (0, 0, 0))
        col[:, :3] = rng.integers(0, 256, size=(len(pos), 1))
        p.upload(1, "rgba8", len(pos), slot_bytes("rgba8", pos, col), np.array([0, 0, -5.0]), np.eye(4), 0, "rgb")
        p.render(eyes(), [NodeDraw(1)])
        return p.read_eye(0)[40:88, 40:88, 0].astype(float)

    assert render(True).std() < 0.7 * render(False).std()


def test_ssao_darkens_a_crease_not_a_flat_wall(make):
    """A floor meeting a wall: occlusion gathers in the crease (row ~69), not on the flat parts."""

    def render(ssao):
        p = make(ssao=ssao, point_size_px=3.0, **{"ssao.radius": 1.0, "ssao.samples": 32})
        wall = grid(120, 120, 12, 12)
        add = lambda k, pts, o: p.upload(
            k,
            "rgba8",
            len(pts),
            slot_bytes("rgba8", pts, rgba(len(pts), (200, 200, 200))),
            np.asarray(o, float),
            np.eye(4),
            0,
            "rgb",
        )
        add(1, wall, (0, 0, -12.0))  # wall 12 m ahead
        add(2, wall[:, [0, 2, 1]], (0, -1.0, -6.0))  # floor 1 m below the eye, up to the wall
        p.render(eyes(), [NodeDraw(2), NodeDraw(1)])
        return p.read_eye(0).astype(float)[..., 0]

    off, on = render(False), render(True)
    dark = off - on
    assert (off[40:64, 40:88] == 200).all()
    assert np.abs(dark[40:64, 40:88]).max() == 0  # the flat wall: untouched
    assert dark[68:73, 40:88].mean() > 25  # the crease
    assert dark[82:91, 40:88].mean() < 8  # the flat floor beyond it


def test_adaptive_sizes_come_per_node_from_the_draw_list(make):
    p = make(point_size="adaptive")
    add_plane(p, 1, z=-10.0, size=8.0, n=12, origin_xy=(-5.0, 0.0))
    add_plane(p, 2, z=-10.0, size=8.0, n=12, origin_xy=(5.0, 0.0))
    p.render(eyes(), [NodeDraw(1, 2.0), NodeDraw(2, 6.0)])
    img = p.read_eye(0)
    small, large = covered(img)[:, :64].sum(), covered(img)[:, 64:].sum()
    assert large > 5 * small > 0  # 144 splats of 2x2 vs 6x6 pixels
    p.configure(base_config(point_size="fixed", point_size_px=3.0))
    p.render(eyes(), [NodeDraw(1, 2.0), NodeDraw(2, 6.0)])
    img = p.read_eye(0)
    assert covered(img)[:, :64].sum() == covered(img)[:, 64:].sum()


def test_several_clouds_each_with_its_model_matrix(make):
    """One multi-draw per cloud (paper Fig. 2: clouds rendered separately, one budget)."""
    p = make()
    pos = grid(60, 60, 6.0, 6.0)
    for key, (dx, color) in enumerate([(-5.0, (255, 0, 0)), (5.0, (0, 0, 255))]):
        model = np.eye(4)
        model[0, 3] = dx
        for sub in range(2):  # two nodes per cloud
            half = pos[sub::2]
            p.upload(
                10 * key + sub,
                "rgba8",
                len(half),
                slot_bytes("rgba8", half, rgba(len(half), color)),
                np.array([0.0, 0.0, -12.0]),
                model,
                0,
                "rgb",
            )
    p.render(eyes(), [NodeDraw(k) for k in (0, 10, 1, 11)])
    img = p.read_eye(0)
    assert tuple(img[64, 24, :3]) == (255, 0, 0) and tuple(img[64, 104, :3]) == (0, 0, 255)
    assert not covered(img)[:, 60:68].any()  # the gap between the two clouds


def test_pool_full_evict_and_upload_budget(gl_ctx):
    p = PointPipeline(gl_ctx, EYE, base_config(upload_budget=5000), capacity_points=10_000)
    try:
        assert add_plane(p, 1, n=70) == 4900
        assert p.upload_budget_left() == 100
        pos = grid(70, 70, 1, 1)
        data = slot_bytes("rgba8", pos, rgba(len(pos), (1, 2, 3)))
        assert p.upload(2, "rgba8", len(pos), data, np.zeros(3), np.eye(4), 0, "rgb")
        assert not p.upload(3, "rgba8", len(pos), data, np.zeros(3), np.eye(4), 0, "rgb")  # full
        p.evict(1)
        assert p.resident() == {2}
        assert p.upload(3, "rgba8", len(pos), data, np.zeros(3), np.eye(4), 0, "rgb")
        assert p.pool_stats()["points"] == 9800
        p.render(eyes(), [NodeDraw(2), NodeDraw(3), NodeDraw(1)])  # 1 is gone: skipped
        assert p.upload_budget_left() == 5000  # new frame
    finally:
        p.release()


@pytest.mark.parametrize("sps", [False, True])
def test_a_point_at_utm_scale_lands_on_its_projected_pixel(make, sps):
    """float64 node-to-eye on the CPU: a point 2,600 km from the origin lands where float64 puts it."""
    from services.render.pipeline import look_at, perspective
    from services.render.point_renderer import EyeView

    p = make(point_size_px=3.0, single_pass_stereo=sps)
    origin = np.array([2_600_000.0, 1_200_000.0, 450.0])
    pos = np.array([[0.0, 0.0, 0.0]], np.float32)
    p.upload(7, "rgba8", 1, slot_bytes("rgba8", pos, rgba(1, (255, 0, 0))), origin, np.eye(4), 0, "rgb")
    tans = [(-1.3963, 1.2443, -1.4703, 1.4690), (-1.2443, 1.3963, -1.4703, 1.4690)]
    eyes_ = []
    for e, t in enumerate(tans):
        eye = origin + [(-0.032 if e == 0 else 0.032) + 0.4, -2.0, 0.3]
        eyes_.append(EyeView(look_at(eye, eye + [0, 1, 0]), perspective(*t, 0.05)))
    p.render(eyes_, [NodeDraw(7)])
    for e in (0, 1):
        img = p.read_eye(e)
        clip = eyes_[e].proj @ eyes_[e].view @ np.r_[origin, 1.0]
        x = (clip[0] / clip[3] + 1) / 2 * EYE[0]
        y = (1 - clip[1] / clip[3]) / 2 * EYE[1]
        ys, xs = np.nonzero(img[..., 0] > 200)
        assert len(xs) and abs(xs.mean() - x) < 1.0 and abs(ys.mean() - y) < 1.0, (e, xs.mean(), x, ys.mean(), y)


def test_set_model_moves_a_cloud_and_reuses_its_matrix(make):
    p = make()
    for k in (1, 2):
        add_plane(p, k, size=3.0, n=40, origin_xy=(-3.0 if k == 1 else 3.0, 0.0))
    p.render(eyes(), [NodeDraw(1), NodeDraw(2)])
    before = covered(p.read_eye(0))
    shift = np.eye(4)
    shift[1, 3] = 4.0  # move node 1 up by 4 m
    for step in range(5):  # a drag: many matrices, one slot
        s = shift.copy()
        s[1, 3] = 4.0 * (step + 1) / 5
        p.set_model([1], s)
    p.render(eyes(), [NodeDraw(1), NodeDraw(2)])
    after = covered(p.read_eye(0))
    assert len(p.store.models) == 2  # identity (node 2) + node 1's
    np.testing.assert_array_equal(after[:, 64:], before[:, 64:])  # node 2 unchanged
    ys_b, ys_a = np.nonzero(before[:, :64])[0].mean(), np.nonzero(after[:, :64])[0].mean()
    assert ys_a < ys_b - 20  # node 1 moved up the image


def _combos():
    """Everything on, everything off, and seeded random mixes of every switch."""
    keys = dict(
        hidden_mesh=(False, True),
        reverse_painter=(False, True),
        single_pass_stereo=(False, True),
        point_size=("fixed", "adaptive"),
        round_points=(False, True),
        paraboloids=(False, True),
        edl=(False, True),
        ssao=(False, True),
        fill=(False, True),
        blur=(False, True),
        msaa=(0, 2, 4),
        color_scheme=("rgb", "classification", "elevation", "level"),
    )
    rng = np.random.default_rng(11)
    out = [{k: v[-1] for k, v in keys.items()}, {k: v[0] for k, v in keys.items()}]
    out += [{k: v[rng.integers(len(v))] for k, v in keys.items()} for _ in range(10)]
    out += [dict(c, point_path="compute") for c in out[:5]]  # the compute point path under the same mixes
    return out


@pytest.mark.parametrize(
    "cfg",
    _combos(),
    ids=lambda c: ",".join(k for k, v in c.items() if v not in (False, 0, "fixed", "rgb", "gl_points")) or "off",
)
def test_any_combination_renders_without_gl_errors(gl_ctx, make, cfg):
    p = make(**cfg)
    keys = _stack(p)
    gl_ctx.error  # noqa: B018 - reading the error clears it
    notes = p.configure(base_config(**cfg))
    p.render(eyes(hidden=hidden_area_ring(0.9, 24)), [NodeDraw(k, 3.0) for k in keys])
    assert gl_ctx.error == "GL_NO_ERROR"
    img = [p.read_eye(e) for e in (0, 1)]
    for e in (0, 1):
        assert covered(img[e]).mean() > 0.2, f"eye {e} nearly empty"
    assert ("early depth" in " ".join(notes)) == bool(cfg["paraboloids"])
