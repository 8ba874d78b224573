"""The compute point path against GL_POINTS: real EGL renders of the same points, both eyes, read
back and compared pixel by pixel (colour and reverse-Z depth), at 1 px, at larger and adaptive
sizes, square and round, as paraboloids, under the hidden-area mask and every post pass."""

import numpy as np
import pytest

from services.render.pipeline import PointPipeline, gl, hidden_area_ring, look_at, perspective
from services.render.pipeline.path_choice import PathChoice
from services.render.pipeline.programs import INT64_ATOMICS, RESOLVE_TILE, word_bits_of
from services.render.pipeline.resolve_choice import PROBE_EVERY
from services.render.point_renderer import EyeView, NodeDraw

from .conftest import EYE, base_config, slot_bytes

NODES = 6


def _scene(pipe):
    """Six nodes of jittered points on tilted, overlapping surfaces 6-14 m away, each its own colour."""
    rng = np.random.default_rng(3)
    for k in range(NODES):
        n = 2500
        xy = rng.uniform(-3.0, 3.0, (n, 2))
        z = 0.35 * xy[:, 0] + rng.normal(0, 0.02, n)  # a tilted surface: depth varies per pixel
        pos = np.c_[xy, z].astype(np.float32)
        col = np.empty((n, 4), np.uint8)
        col[:, :3] = np.clip(np.array([40 * k + 30, 200 - 30 * k, 90 + 25 * k]) + rng.integers(-20, 20, (n, 3)), 0, 255)
        col[:, 3] = 255
        origin = np.array([rng.uniform(-2, 2), rng.uniform(-2, 2), -6.0 - 1.6 * k])
        rot = np.eye(4)
        assert pipe.upload(k, "rgba8", n, slot_bytes("rgba8", pos @ rot[:3, :3].T, col), origin, rot, 0, "rgb")
    return NODES


def _corner(pipe):
    """One node in the upper right of the view, beyond its top and right edges: most of the image
    stays empty."""
    rng = np.random.default_rng(5)
    pos = np.c_[rng.uniform(0.5, 6.0, (3000, 2)), rng.normal(0, 0.02, 3000)].astype(np.float32)
    col = np.full((3000, 4), 255, np.uint8)
    col[:, :3] = rng.integers(60, 200, (3000, 3))
    assert pipe.upload(0, "rgba8", 3000, slot_bytes("rgba8", pos, col), np.array([0.0, 0.0, -4.0]), np.eye(4), 0, "rgb")
    return 1


def _eyes(hidden=None):
    """Two eyes 6.4 cm apart with mirrored asymmetric frusta, as a headset's."""
    out = []
    for dx, tan in ((-0.032, (-1.1, 0.9, -1.0, 1.0)), (0.032, (-0.9, 1.1, -1.0, 1.0))):
        out.append(
            EyeView(look_at((dx, 0.0, 0.0), (dx, 0.0, -1.0), up=(0.0, 1.0, 0.0)), perspective(*tan, 0.1), hidden)
        )
    return out


def _render(
    gl_ctx,
    path,
    sizes,
    hidden=False,
    eye=EYE,
    scene=_scene,
    gl_points_above_px=np.inf,
    positions_texture=True,
    fullscreen=False,
    **cfg,
):
    """Both eyes' images and depths and the frame's stats; the compute path splats every node
    itself unless ``gl_points_above_px`` hands the larger ones to GL_POINTS, reads positions
    from their storage buffer without ``positions_texture`` (a driver whose buffer textures are
    smaller than the pool), and resolves by tiles unless ``fullscreen``."""
    config = base_config(point_path=path, hidden_mesh=hidden, **cfg)
    p = PointPipeline(gl_ctx, eye, config, capacity_points=NODES * 2500 + 64)
    p.point_pass.gl_points_above_px = gl_points_above_px
    if fullscreen:
        p.resolve_choice.record(1, 1)  # as if the tiles had covered the whole image
    if not positions_texture:
        gl.delete_texture(p.point_pass.positions_texture)
        p.point_pass.positions_texture = 0
        p.point_pass.configure(p.opts)  # its variants compile again, without the texture
    try:
        nodes = scene(p)
        ring = hidden_area_ring(0.85, 48) if hidden else None
        gl_ctx.error  # noqa: B018 - reading the error clears it
        stats = p.render(_eyes(ring), [NodeDraw(k, s) for k, s in zip(range(nodes), sizes)])
        assert gl_ctx.error == "GL_NO_ERROR"
        assert path != "compute" or stats["resolve"] == ("fullscreen" if fullscreen else "tiled")
        return [p.read_eye(e).astype(int) for e in (0, 1)], [p.read_depth(e) for e in (0, 1)], stats
    finally:
        p.release()


#: the compute path's 32-bit words (llvmpipe: no 64-bit atomics): 20 depth bits (15 of mantissa),
#: 12 of colour (4 per channel)
DEPTH_REL = 2.0**-15
COLOR_TOL = 9  # 255 / 15 / 2, rounded up


EVERY_PASS = dict(
    point_size="adaptive", point_size_px=1.0, round_points=True, hidden=True, edl=True, ssao=True, fill=True, blur=True
)
CASES = {
    "1 px": ([1.0] * NODES, dict(point_size_px=1.0)),
    "1 px, positions from the storage buffer": ([1.0] * NODES, dict(point_size_px=1.0, positions_texture=False)),
    "3 px squares": ([1.0] * NODES, dict(point_size_px=3.0)),
    "3 px squares, fullscreen resolve": ([1.0] * NODES, dict(point_size_px=3.0, fullscreen=True)),
    "4 px disks": ([1.0] * NODES, dict(point_size_px=4.0, round_points=True)),
    "adaptive sizes": (
        [1.0, 1.4, 2.0, 2.5, 4.0, 7.0],
        dict(point_size="adaptive", point_size_px=1.0, round_points=True),
    ),
    "paraboloids": ([1.0] * NODES, dict(point_size_px=6.0, round_points=True, paraboloids=True)),
    "adaptive sizes, the larger by GL_POINTS": (
        [1.0, 1.4, 2.0, 2.5, 4.0, 7.0],
        dict(point_size="adaptive", point_size_px=1.0, round_points=True, gl_points_above_px=2.2),
    ),
    "paraboloids, the larger by GL_POINTS": (
        [1.0, 3.0, 1.0, 5.0, 1.0, 8.0],
        dict(point_size="adaptive", point_size_px=1.0, round_points=True, paraboloids=True, gl_points_above_px=4.0),
    ),
    "mask and every post pass": ([2.0, 3.0, 2.0, 4.0, 3.0, 5.0], dict(EVERY_PASS, gl_points_above_px=3.5)),
    "mask and every post pass, fullscreen resolve": ([2.0, 3.0, 2.0, 4.0, 3.0, 5.0], dict(EVERY_PASS, fullscreen=True)),
}


@pytest.mark.parametrize("case", list(CASES))
def test_the_compute_path_draws_what_gl_points_draws(gl_ctx, case):
    sizes, cfg = CASES[case]
    (gi, gd, gs), (ci, cd, cs) = (_render(gl_ctx, path, sizes, **cfg) for path in ("gl_points", "compute"))
    assert gs["point_path"] == "gl_points" and cs["point_path"] == "compute"
    assert gs["points"] == cs["points"] == NODES * 2500
    above = cfg.get("gl_points_above_px", np.inf)
    assert cs["gl_points_nodes"] == sum(s > above for s in sizes)
    for e in (0, 1):
        hit_g, hit_c = gd[e] > 0, cd[e] > 0
        assert 0.15 < hit_g.mean() < 0.95, f"eye {e}: GL_POINTS covered {hit_g.mean():.0%}"
        # coverage: the same pixels (a point on a pixel border may round either way)
        assert (hit_g != hit_c).mean() < 0.005, (
            f"eye {e}: {(hit_g != hit_c).mean():.2%} of pixels covered by one path only"
        )
        both = hit_g & hit_c
        # the same point wins where both drew: colour within the word's precision, depth likewise
        differ = np.abs(gi[e] - ci[e])[both].max(axis=-1) > COLOR_TOL
        assert differ.mean() < 0.02, f"eye {e}: {differ.mean():.2%} of the drawn pixels differ in colour"
        rel = np.abs(cd[e][both] - gd[e][both]) / gd[e][both]
        assert np.quantile(rel, 0.97) <= DEPTH_REL, f"eye {e}: depth off by {np.quantile(rel, 0.97):.2e}"
    assert np.abs(gi[0] - gi[1]).max() > 0  # the eyes do differ: eye 1 is not a copy of eye 0


def test_the_resolve_writes_every_tile_a_point_touched_and_only_those(gl_ctx):
    """An eye size that is no multiple of the resolve tile (partial tiles on the right and at the
    top) and one node far off to one side: most tiles stay empty, the drawn ones match GL_POINTS
    to the edge of the image, and the empty ones are exactly the background."""
    eye = (100, 90)
    assert eye[0] % RESOLVE_TILE and eye[1] % RESOLVE_TILE
    (gi, gd, _), (ci, cd, _) = (
        _render(gl_ctx, path, [3.0], eye=eye, scene=_corner, point_size_px=3.0) for path in ("gl_points", "compute")
    )
    for e in (0, 1):
        hit_g, hit_c = gd[e] > 0, cd[e] > 0
        assert 0.05 < hit_g.mean() < 0.5, f"eye {e}: GL_POINTS covered {hit_g.mean():.0%}"
        assert hit_g[0].mean() > 0.3 and hit_g[:, -1].mean() > 0.3  # it reaches the partial tiles
        assert (hit_g != hit_c).mean() < 0.005
        assert (ci[e][~hit_c] == gi[e][~hit_g][0]).all()  # background, exactly
        both = hit_g & hit_c
        assert (np.abs(gi[e] - ci[e])[both].max(axis=-1) > COLOR_TOL).mean() < 0.02


def test_the_resolve_goes_fullscreen_once_the_tiles_cover_most_of_the_image(gl_ctx):
    """The tiled resolve counts its pixels; read two frames later, a view whose tiles cover more
    than half the image is resolved fullscreen (no flags), and a tiled frame now and then
    measures again."""
    p = PointPipeline(gl_ctx, EYE, base_config(point_path="compute", point_size_px=3.0), capacity_points=NODES * 2500)
    try:
        _scene(p)
        draws = [NodeDraw(k, 3.0) for k in range(NODES)]
        gl_ctx.error  # noqa: B018 - reading the error clears it (a pipeline made after another sets one)
        modes = [p.render(_eyes(), draws)["resolve"] for _ in range(4 + PROBE_EVERY)]
        covered = p.resolve_choice.covered
        assert 0.5 < covered <= 1.0  # the test scene covers most tiles at 128 x 128 px per eye
        assert modes[:3] == ["tiled"] * 3  # the first measurement is read on the third frame
        assert modes[3 : 3 + PROBE_EVERY] == ["fullscreen"] * PROBE_EVERY
        assert modes[3 + PROBE_EVERY] == "tiled"  # a probe
        assert gl_ctx.error == "GL_NO_ERROR"
    finally:
        p.release()


def test_the_mask_stays_black_under_the_compute_path(gl_ctx):
    imgs, depth, _ = _render(gl_ctx, "compute", [3.0] * NODES, hidden=True, point_size_px=3.0)
    yy, xx = np.mgrid[0 : EYE[1], 0 : EYE[0]]
    r = np.hypot((xx + 0.5) / (EYE[0] / 2) - 1, (yy + 0.5) / (EYE[1] / 2) - 1)
    for e in (0, 1):
        assert (imgs[e][r > 0.9][:, :3] == 0).all()
        assert (depth[e][r > 0.9] == 1.0).all()


def test_64_bit_words_where_the_driver_has_64_bit_atomics():
    assert word_bits_of(set(INT64_ATOMICS) | {"GL_ARB_compute_shader"}) == 64
    assert word_bits_of({"GL_ARB_gpu_shader_int64"}) == 32  # llvmpipe: int64, but no 64-bit atomics


def test_auto_times_both_paths_and_keeps_the_faster(gl_ctx):
    p = PointPipeline(gl_ctx, EYE, base_config(point_path="auto", point_size_px=1.0), capacity_points=NODES * 2500 + 64)
    try:
        paths = [p.render(_eyes(), [])["point_path"]]  # an empty frame times nothing
        _scene(p)
        draws = [NodeDraw(k, 1.0) for k in range(NODES)]
        while p.path_choice.measuring:
            paths.append(p.render(_eyes(), draws)["point_path"])
            assert len(paths) < 20
        rep = p.path_choice.report()
        assert paths[:3] == ["gl_points", "gl_points", "compute"]  # alternating, gl_points first
        assert paths[1:].count("gl_points") == paths.count("compute") == 4  # 1 warm-up + 3 timed each
        assert rep["point_path"] == min(("gl_points", "compute"), key=lambda k: rep[f"{k}_ms"])
        chosen = rep["point_path"]
        assert all(p.render(_eyes(), draws)["point_path"] == chosen for _ in range(3))
        # a snapshot that changes nothing the pipeline draws with (its NaN elevation ends are new
        # float objects each time) keeps the choice: the soak's API clients set a key 2.4 times a
        # second, and each used to start both paths' timing again
        p.configure(
            {
                **base_config(point_path="auto", point_size_px=1.0),
                "point_size_max_px": 12.5,
                "elevation.min": float("nan"),
            }
        )
        assert not p.path_choice.measuring and p.render(_eyes(), draws)["point_path"] == chosen
        p.configure(base_config(point_path="auto", point_size_px=2.0))  # a new config: timed anew
        assert p.path_choice.measuring
        p.configure(base_config(point_path="auto", msaa=4))
        assert p.path_choice.report()["point_path"] == "gl_points"
    finally:
        p.release()


def test_a_choice_takes_the_median_of_its_rounds():
    c = PathChoice(rounds=3, warmup=1)
    for ms_gl, ms_cs in ((50, 90), (10, 5), (11, 6), (100, 4), (12, 7)):
        c.record(c.next_path(), ms_gl, 1000)
        c.record(c.next_path(), ms_cs, 1000)
    assert c.report()["point_path"] == "compute"  # medians 11 vs 5 ms: one slow frame does not decide
    assert c.report()["gl_points_ms"] == 11.0 and c.report()["compute_ms"] == 5.0


def test_a_choice_made_on_few_points_is_timed_again_when_the_frames_grow():
    c = PathChoice(rounds=1, warmup=0, regrow=4.0)
    c.record(c.next_path(), 5.0, 1000)
    c.record(c.next_path(), 9.0, 1000)
    assert c.report()["point_path"] == "gl_points"
    assert not c.seen(4000) and c.report()["point_path"] == "gl_points"
    assert c.seen(4001) and c.measuring  # four times the points: timed again
    c.record(c.next_path(), 50.0, 4001)
    c.record(c.next_path(), 20.0, 4001)
    assert c.report()["point_path"] == "compute"
    fixed = PathChoice(only="gl_points")
    assert not fixed.seen(10**9) and fixed.report()["point_path"] == "gl_points"
