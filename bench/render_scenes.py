"""The scenes of `pcvr bench render` and the draw set each one is measured with.

Why these scenes: the paper's Fig. 9 measures a close-up and a zoomed-out view of a large outdoor
cloud and a close-up of a compact real scan; the ratios of Tables 1 and 2 only mean something on
a draw set like the running system's, so the outdoor cloud gets two LoD levels of tiles and a
detail choice, and the real scan is built by services.loader.build and selected by services.lod.
The draw set is chosen once per scene (dynamic budget off, as in the paper), so every technique
is timed on the same points.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np


def _eye_size(text: str | None) -> tuple[int, int]:
    """``PCVR_BENCH_EYE_SIZE`` (``WxH``, e.g. the paper's 1512x1680) or the default 640x720."""
    if not text:
        return (640, 720)
    w, _, h = text.lower().partition("x")
    return (int(w), int(h))


#: pixels per eye; the GPU kit (bench/gpu/run.sh) sets the paper's 1512x1680 through the environment
EYE_SIZE = _eye_size(os.environ.get("PCVR_BENCH_EYE_SIZE"))
IPD = 0.064
#: per eye (l, r, b, t) tangents, roughly an HTC Vive's (the inner side is narrower)
TANGENTS = ((-1.39, 1.25, -1.47, 1.47), (-1.25, 1.39, -1.47, 1.47))


# -- scenes -----------------------------------------------------------------------------------
class Scene:
    """Nodes (float32 positions relative to float64 origins, rgba8), LoD level, spacing, a camera."""

    def __init__(self, name):
        self.name = name
        self.pos: list[np.ndarray] = []
        self.rgba: list[np.ndarray] = []
        self.origin: list[np.ndarray] = []
        self.level: list[int] = []
        self.spacing: list[float] = []
        self.radius: list[float] = []
        self.parent: list[int] = []  # coarse tile index of a fine node, -1 for coarse nodes
        self.eye = np.zeros(3)
        self.target = np.zeros(3)
        self.budget = 1_000_000

    def add(self, pts: np.ndarray, cols: np.ndarray, level: int, spacing: float, parent: int = -1) -> int:
        o = (pts.min(0) + pts.max(0)) / 2 if len(pts) else np.zeros(3)
        self.pos.append((pts - o).astype(np.float32))
        self.rgba.append(cols)
        self.origin.append(o)
        self.level.append(level)
        self.spacing.append(spacing)
        self.radius.append(float(np.linalg.norm(pts.max(0) - pts.min(0)) / 2) if len(pts) else 0.0)
        self.parent.append(parent)
        return len(self.pos) - 1


def _colors(n, base, rng, jitter=25):
    c = np.empty((n, 4), np.uint8)
    c[:, :3] = np.clip(np.asarray(base) + rng.integers(-jitter, jitter, (n, 3)), 0, 255)
    c[:, 3] = 255
    return c


def outdoor(points: int, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Terrain with streets and box buildings on a 600 m square, about ``points`` points, UTM origin."""
    rng = np.random.default_rng(seed)
    size = 600.0
    n_ground = int(points * 0.6)
    g = rng.uniform(0, size, (n_ground, 2))
    gz = 2.0 * np.sin(g[:, 0] / 60) + 1.5 * np.cos(g[:, 1] / 45)
    street = (np.mod(g[:, 0], 60) < 12) | (np.mod(g[:, 1], 60) < 12)
    gc = np.where(street[:, None], _colors(n_ground, (90, 90, 95), rng), _colors(n_ground, (95, 140, 60), rng))
    pts, cols = [np.c_[g, gz]], [gc]
    blocks = [(x, y) for x in range(12, 600, 60) for y in range(12, 600, 60)]
    per = int(points * 0.4 / len(blocks))
    for bx, by in blocks:
        w, d, h = rng.uniform(15, 40), rng.uniform(15, 40), rng.uniform(8, 45)
        x0, y0 = bx + rng.uniform(2, 46 - w if w < 44 else 2), by + rng.uniform(2, 46 - d if d < 44 else 2)
        face = rng.integers(0, 5, per)
        u, v = rng.uniform(0, 1, per), rng.uniform(0, 1, per)
        x = np.select([face == 0, face == 1, face == 2, face == 3], [x0 + u * w, x0 + u * w, x0, x0 + w], x0 + u * w)
        y = np.select([face == 0, face == 1, face == 2, face == 3], [y0, y0 + d, y0 + u * d, y0 + u * d], y0 + v * d)
        z = np.where(face == 4, h, v * h) + 2.0 * np.sin(x / 60) + 1.5 * np.cos(y / 45)
        pts.append(np.c_[x, y, z])
        cols.append(
            np.where((face == 4)[:, None], _colors(per, (150, 70, 60), rng), _colors(per, (200, 190, 170), rng))
        )
    p = np.concatenate(pts) + np.array([500_000.0, 5_700_000.0, 40.0])
    return p, np.concatenate(cols)


def tiles(scene: Scene, p: np.ndarray, c: np.ndarray, coarse: float, fine: float, keep: int = 16) -> None:
    """Two LoD levels: coarse tiles hold every ``keep``-th point, their fine tiles all points."""
    lo = p[:, :2].min(0)
    ci = np.floor((p[:, :2] - lo) / coarse).astype(int)
    fi = np.floor((p[:, :2] - lo) / fine).astype(int)
    per_side = int(round(coarse / fine))
    ckey = ci[:, 0] * 10_000 + ci[:, 1]
    order = np.argsort(ckey, kind="stable")
    bounds = np.flatnonzero(np.diff(ckey[order])) + 1
    for grp in np.split(order, bounds):
        area = coarse * coarse
        cid = scene.add(p[grp[::keep]], c[grp[::keep]], 0, np.sqrt(area * keep / len(grp)))
        fkey = (fi[grp, 0] % per_side) * per_side + fi[grp, 1] % per_side
        fo = np.argsort(fkey, kind="stable")
        fb = np.flatnonzero(np.diff(fkey[fo])) + 1
        for sub in np.split(grp[fo], fb):
            scene.add(p[sub], c[sub], 1, np.sqrt(fine * fine / len(sub)), parent=cid)


def cached_dataset(path: Path, cache: Path | None = None, quiet: bool = False):
    """``path`` built with services.loader.build into bench/cache/ once, opened: the real scan
    the render and quality benchmarks share."""
    from protocol.dataset import open_dataset
    from services.loader.build import build_dataset

    cache = cache or Path(__file__).resolve().parent / "cache"
    out = cache / (Path(path).stem + ".pcvr")
    if not (out / "meta.json").exists():
        cache.mkdir(parents=True, exist_ok=True)
        build_dataset([str(path)], str(out), force=True, quiet=quiet)
    return open_dataset(out)


def real_scan(path: Path, cache: Path | None = None) -> Scene:
    """Scene 3 from the real pipeline's data: ``path`` from :func:`cached_dataset`, every kd-tree
    node read from the dataset (positions relative to the node's box centre in float64, the
    scan's own RGB); the draw set is chosen by services.lod."""
    ds = cached_dataset(path, cache)
    s = Scene(f"3: close-up, compact real scan ({path.name}, built, services.lod selection)")
    cols = ("X", "Y", "Z", "red", "green", "blue")
    for node in range(len(ds.nodes)):
        b = ds.read_node(node, cols)
        p = np.stack([b.column(i).to_numpy() for i in range(3)], axis=1) * ds.scale + ds.offset
        rgb = np.stack([b.column(i).to_numpy() for i in range(3, 6)], axis=1)
        c = np.empty((len(p), 4), np.uint8)
        c[:, :3] = rgb >> (8 if rgb.max(initial=0) > 255 else 0)
        c[:, 3] = 255
        s.add(p, c, int(ds.nodes.depth[node]), float(ds.nodes.spacing[node]))
    s.nodes = ds.nodes
    lo, hi = ds.nodes.bbox_min[0], ds.nodes.bbox_max[0]
    mid = (lo + hi) / 2
    s.target = np.array([mid[0], mid[1], lo[2] + 5])
    s.eye = s.target + np.array([-60.0, -45.0, 35.0])
    s.budget = int(ds.nodes.subtree_count[0])
    ds.close()
    return s


def paper_scenes(points: int, budget: int) -> list[Scene]:
    """Scenes 1 and 2: one synthetic outdoor cloud of ``points`` points, seen close up from a
    street at eye height (``budget`` points) and zoomed out from 350 m up (half the budget)."""
    p, c = outdoor(points)
    s1 = Scene("1: close-up, large outdoor cloud")
    tiles(s1, p, c, coarse=60.0, fine=15.0)
    s1.eye = np.array([500_000.0 + 306.0, 5_700_000.0 + 250.0, 40.0 + 1.7 + 2.0])  # in a street, eye height
    s1.target = s1.eye + np.array([0.0, 100.0, -1.0])
    s1.budget = budget
    s2 = Scene("2: zoomed out, large outdoor cloud")
    s2.__dict__.update({k: v for k, v in s1.__dict__.items() if k != "name"})
    s2.eye = np.array([500_000.0 + 300.0, 5_700_000.0 - 150.0, 40.0 + 350.0])
    s2.target = np.array([500_000.0 + 300.0, 5_700_000.0 + 300.0, 40.0])
    s2.budget = budget // 2
    return [s1, s2]


# -- views and selection ----------------------------------------------------------------------
def eye_views(scene: Scene, hidden: bool = True):
    from services.render.pipeline import hidden_area_ring, look_at, perspective
    from services.render.point_renderer import EyeView

    head = look_at(scene.eye, scene.target)
    out = []
    for e, (l, r, b, t) in enumerate(TANGENTS):
        shift = np.eye(4)
        shift[0, 3] = IPD / 2 if e == 0 else -IPD / 2  # eye-from-head: left eye sees the world shifted right
        mesh = hidden_area_ring(1.0, 48, center=(0.05 if e == 0 else -0.05, 0.0)) if hidden else None
        out.append(EyeView(shift @ head, perspective(l, r, b, t, 0.05), mesh))
    return out


def select(scene: Scene, eyes, refine_px: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Frustum of both eyes + two-level detail choice + nearest-first budget: keys and sizes.

    A coarse tile is replaced by its fine tiles when its point spacing projects to more than
    ``refine_px`` pixels (detail culling); the nearest nodes fill the fixed budget.
    """
    if getattr(scene, "nodes", None) is not None:
        return select_lod(scene, eyes)
    origin = np.asarray(scene.origin)
    radius = np.asarray(scene.radius)
    level = np.asarray(scene.level)
    parent = np.asarray(scene.parent)
    visible = np.zeros(len(origin), bool)
    dist = None
    for ev in eyes:
        ve = origin @ ev.view[:3, :3].T + ev.view[:3, 3]
        z = -ve[:, 2]
        ok = z + radius > 0.05
        for axis, (lo, hi) in ((0, (ev.proj[0, 0], ev.proj[0, 2])), (1, (ev.proj[1, 1], ev.proj[1, 2]))):
            # |x_ndc| <= 1 widened by the node radius (conservative)
            ndc = (lo * ve[:, axis] + hi * ve[:, 2]) / np.maximum(z, 1e-3)
            slack = lo * radius / np.maximum(z, 1e-3) * 1.5
            ok &= np.abs(ndc) <= 1 + slack
        visible |= ok
        d = np.linalg.norm(ve, axis=1)
        dist = d if dist is None else np.minimum(dist, d)
    coarse_ids = np.flatnonzero(level == 0)
    focal = eyes[0].proj[1, 1] * EYE_SIZE[1] / 2
    spacing = np.asarray(scene.spacing)
    if len(coarse_ids) and (parent >= 0).any():
        refine = np.zeros(len(origin), bool)
        refine[coarse_ids] = spacing[coarse_ids] * focal / np.maximum(dist[coarse_ids], 0.1) > refine_px
        use = np.where(parent >= 0, refine[np.maximum(parent, 0)], ~refine) & visible
    else:
        use = visible
    ids = np.flatnonzero(use)
    ids = ids[np.argsort(dist[ids], kind="stable")]
    counts = np.array([len(scene.pos[i]) for i in ids])
    ids = ids[np.cumsum(counts) <= scene.budget]
    sizes = np.clip(spacing[ids] * focal / np.maximum(dist[ids], 0.1), 1.0, 12.0)
    return ids.astype(np.int64), sizes.astype(np.float32)


def select_lod(scene: Scene, eyes) -> tuple[np.ndarray, np.ndarray]:
    """services.lod's selection (what the render loop draws): every node resident, both eyes,
    the scene's fixed budget, adaptive sizes from the default config keys."""
    from protocol import config as cfgmod
    from services.lod import CloudView, Eye, SelectionRequest
    from services.lod import select as lod_select

    lod_eyes = tuple(Eye(e.view, e.proj, EYE_SIZE, "zero_to_one") for e in eyes)
    resident = {0: np.arange(len(scene.nodes.parent), dtype=np.int64)}
    req = SelectionRequest.from_config(
        cfgmod.defaults(), (CloudView(0, scene.nodes),), lod_eyes, resident=resident, budget_points=scene.budget
    )
    sel = lod_select(req)
    return sel.draw_node.astype(np.int64), sel.draw_point_size_px.astype(np.float32)
