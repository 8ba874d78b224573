"""`pcvr bench render`: the paper's Tables 1 and 2 on this machine, against a bare GL_POINTS floor.

Three scenes like the paper's (Fig. 9): a close-up and a zoomed-out view of a large outdoor cloud
(synthetic terrain + buildings, two LoD levels of tiles), and a close-up of a compact real scan
(data/vol_total.laz, 498,868 points, built with services.loader.build into bench/cache/ and selected
by services.lod, as the running system does). The draw set is selected once per scene (scenes 1-2:
frustum of both eyes, coarse tiles far away, nearest first up to a fixed budget; scene 3: the LoD
service's SelectionRequest with every node resident; dynamic budget off, as in the paper), then
every technique of Tables 1 and 2 is rendered alone on top of the default (all techniques off, fixed 2 px square points, nodes in storage order), reporting
ms/frame (best of N glFinish'd wall times, and the GL timer query), the ratio to the default and the points
drawn. The floor is one plain glDrawArrays(GL_POINTS) per eye of the same points, pre-transformed
to one float32 frame. Separately: the render process's CPU time per frame at 50..5,000 nodes.
Also the compute-shader point path (point_path = compute) against GL_POINTS, both at 1 px, in
points per second. Measures only; figures go into bench/RESULTS.md by hand.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

EYE_SIZE = (640, 720)
IPD = 0.064
#: per eye (l, r, b, t) tangents, roughly an HTC Vive's (the inner side is narrower)
TANGENTS = ((-1.39, 1.25, -1.47, 1.47), (-1.25, 1.39, -1.47, 1.47))

DEFAULT = dict(hidden_mesh=False, reverse_painter=False, single_pass_stereo=False, point_size="fixed",
               point_size_px=2.0, round_points=False, paraboloids=False, edl=False, ssao=False, fill=False,
               blur=False, msaa=0, color_scheme="rgb", dynamic_budget=False)
#: (label, table, changes over DEFAULT)
TECHNIQUES = (
    ("default", 1, {}),
    ("hidden mesh", 1, {"hidden_mesh": True}),
    ("reverse painter's", 1, {"reverse_painter": True}),
    ("single-pass stereo", 1, {"single_pass_stereo": True}),
    ("adaptive pt. size", 2, {"point_size": "adaptive", "point_size_px": 1.0}),
    ("SSAO", 2, {"ssao": True}),
    ("EDL", 2, {"edl": True}),
    ("filling", 2, {"fill": True}),
    ("blurring", 2, {"blur": True}),
    ("multisampling 4x", 2, {"msaa": 4}),
    ("paraboloids def. (5 px)", 2, {"point_size_px": 5.0, "round_points": True}),
    ("paraboloids (5 px)", 2, {"point_size_px": 5.0, "round_points": True, "paraboloids": True}),
    # the second point path (DESIGN "Rendering"), against GL_POINTS at the same 1 px
    ("GL_POINTS 1 px", 3, {"point_size_px": 1.0}),
    ("compute rasterizer (1 px)", 3, {"point_size_px": 1.0, "point_path": "compute"}),
)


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
        self.parent: list[int] = []     # coarse tile index of a fine node, -1 for coarse nodes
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
        cols.append(np.where((face == 4)[:, None], _colors(per, (150, 70, 60), rng), _colors(per, (200, 190, 170), rng)))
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


def real_scan(path: Path, cache: Path | None = None) -> Scene:
    """Scene 3 from the real pipeline's data: ``path`` built with services.loader.build into
    bench/cache/ (once), every kd-tree node read from the dataset (positions relative to the
    node's box centre in float64, the scan's own RGB); the draw set is chosen by services.lod."""
    from protocol.dataset import open_dataset
    from services.loader.build import build_dataset

    cache = cache or Path(__file__).resolve().parent / "cache"
    out = cache / (path.stem + ".pcvr")
    if not (out / "meta.json").exists():
        cache.mkdir(parents=True, exist_ok=True)
        build_dataset([str(path)], str(out), force=True)
    ds = open_dataset(out)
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


# -- views and selection ----------------------------------------------------------------------
def eye_views(scene: Scene, hidden: bool = True):
    from services.render.pipeline import EyeView, hidden_area_ring, look_at, perspective

    head = look_at(scene.eye, scene.target)
    out = []
    for e, (l, r, b, t) in enumerate(TANGENTS):
        shift = np.eye(4)
        shift[0, 3] = IPD / 2 if e == 0 else -IPD / 2       # eye-from-head: left eye sees the world shifted right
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
    from services.lod import CloudView, Eye, SelectionRequest, select as lod_select

    lod_eyes = tuple(Eye(e.view, e.proj, EYE_SIZE, "zero_to_one") for e in eyes)
    resident = {0: np.arange(len(scene.nodes.parent), dtype=np.int64)}
    req = SelectionRequest.from_config(cfgmod.defaults(), (CloudView(0, scene.nodes),), lod_eyes,
                                       resident=resident, budget_points=scene.budget)
    sel = lod_select(req)
    return sel.draw_node.astype(np.int64), sel.draw_point_size_px.astype(np.float32)


# -- measurement ------------------------------------------------------------------------------
def upload_scene(pipe, scene: Scene, ids) -> None:
    from protocol.point_layout import SlotLayout

    for i in ids:
        pos, col = scene.pos[i], scene.rgba[i]
        sl = SlotLayout("rgba8", len(pos))
        buf = bytearray(sl.nbytes)
        buf[: pos.nbytes] = pos.tobytes()
        buf[sl.position_bytes: sl.position_bytes + col.nbytes] = col.tobytes()
        if not pipe.upload(int(i), "rgba8", len(pos), buf, scene.origin[i], np.eye(4), scene.level[i], "rgb"):
            raise RuntimeError("the benchmark's point pool is too small")


def timed(render, ctx, frames: int, warmup: int = 1) -> tuple[float, float | None]:
    for _ in range(warmup):
        render()
        ctx.finish()
    wall, gpu = [], []
    for _ in range(frames):
        t = time.perf_counter()
        r = render()
        ctx.finish()
        wall.append(time.perf_counter() - t)
        if isinstance(r, dict) and r.get("gpu_ms"):
            gpu.append(r["gpu_ms"])
    # best of N: the machine is shared, interference only ever adds time
    return float(np.min(wall) * 1e3), (float(np.min(gpu)) if gpu else None)


class Floor:
    """The same points as one plain GL_POINTS draw per eye: the cost of rasterising them at all."""

    def __init__(self, ctx, scene: Scene, ids, size_px: float):
        from services.render.pipeline import gl
        from services.render.pipeline.programs import ProgramCache
        from services.render.pipeline.residency import attribute_words

        self.ctx = ctx
        self.size_px = size_px
        rel = np.concatenate([scene.pos[i] + (scene.origin[i] - scene.eye) for i in ids]).astype(np.float32)
        words = np.concatenate([attribute_words("rgba8", scene.rgba[i], len(scene.rgba[i])) for i in ids])
        self.prog = ProgramCache(ctx).post("bare")
        self.vbo, self.cbo = ctx.buffer(rel.tobytes()), ctx.buffer(words.tobytes())
        self.vao = ctx.vertex_array(self.prog, [(self.vbo, "3f", "in_pos"), (self.cbo, "u", "in_attr")])
        self.color = ctx.texture((2 * EYE_SIZE[0], EYE_SIZE[1]), 4)
        self.depth = gl.depth32f(ctx, self.color.size)
        self.fbo = ctx.framebuffer([self.color], self.depth)
        self.n = len(rel)
        self.scene = scene
        self.gl = gl

    def render(self, eyes):
        import moderngl

        ctx = self.ctx
        self.gl.reverse_z(ctx)
        ctx.enable(moderngl.DEPTH_TEST | moderngl.PROGRAM_POINT_SIZE)
        self.fbo.use()
        self.fbo.clear(0, 0, 0, 0, depth=0.0)
        self.prog["u_size"].value = self.size_px
        w, h = EYE_SIZE
        for e, ev in enumerate(eyes):
            t = np.eye(4)
            t[:3, 3] = self.scene.eye                                  # float64: camera-relative points
            mvp = (ev.proj @ ev.view @ t).astype(np.float32)
            self.prog["u_mvp"].write(mvp.T.tobytes())
            self.fbo.viewport = (e * w, 0, w, h)
            self.vao.render(moderngl.POINTS)

    def release(self):
        for o in (self.vao, self.vbo, self.cbo, self.fbo, self.color, self.depth):
            o.release()


#: fragment-bound check of the early-z techniques: big splats, so shading dominates vertex work
EARLY_Z = (
    ("8 px points", {"point_size_px": 8.0}),
    ("8 px + hidden mesh", {"point_size_px": 8.0, "hidden_mesh": True}),
    ("8 px + reverse painter's", {"point_size_px": 8.0, "reverse_painter": True}),
    ("8 px + both", {"point_size_px": 8.0, "hidden_mesh": True, "reverse_painter": True}),
)


def run_scene(ctx, scene: Scene, frames: int, log, techniques=None) -> dict:
    """Every technique gets its own pipeline (same nodes uploaded), and the frames are interleaved
    round-robin across techniques and the floor: interference from other work on this shared
    machine then hits every row alike, and the best of the rounds is reported."""
    from services.render.pipeline import DrawList, PointPipeline

    eyes = eye_views(scene)
    ids, sizes = select(scene, eyes)
    points = int(sum(len(scene.pos[i]) for i in ids))
    order = np.random.default_rng(0).permutation(len(ids))          # "storage order"
    draws = DrawList(ids[order], sizes[order])
    t0 = time.perf_counter()
    floor = Floor(ctx, scene, ids, DEFAULT["point_size_px"])
    runs = {"bare GL_POINTS floor": (0, None, lambda: floor.render(eyes), [])}
    pipes = []
    for label, table, changes in techniques or TECHNIQUES:
        pipe = PointPipeline(ctx, EYE_SIZE, dict(DEFAULT, **changes), capacity_points=points + 1024,
                             max_nodes=len(scene.pos) + 16)
        upload_scene(pipe, scene, ids[order])                       # loading order: not by depth
        pipes.append(pipe)
        runs[label] = (table, pipe, (lambda p=pipe: p.render(eyes, draws)), list(pipe.notes))
    wall = {k: [] for k in runs}
    work = {k: [] for k in runs}
    gpu = {k: [] for k in runs}
    stats = {}
    for k, (_, _, fn, _) in runs.items():                            # warm-up: compile, first touch
        fn()
        ctx.finish()
    for _ in range(frames):
        for k, (_, _, fn, _) in runs.items():
            t, c = time.perf_counter(), time.process_time()
            r = fn()
            ctx.finish()
            wall[k].append((time.perf_counter() - t) * 1e3)
            work[k].append((time.process_time() - c) * 1e3)     # all threads: llvmpipe's work
            if isinstance(r, dict):
                stats[k] = r
                if r.get("gpu_ms"):
                    gpu[k].append(r["gpu_ms"])
    rows = {}
    for k, (table, pipe, _, notes) in runs.items():
        st = stats.get(k, {"points": floor.n, "nodes": 1})
        rows[k] = dict(table=table, ms=min(wall[k]), median_ms=float(np.median(wall[k])), cpu_ms=min(work[k]),
                       gpu_ms=min(gpu[k]) if gpu[k] else None, points=st["points"], nodes=st["nodes"], notes=notes)
        log(f"  {k:26s} {rows[k]['ms']:8.1f} ms wall (median {rows[k]['median_ms']:.1f}), {rows[k]['cpu_ms']:8.1f} ms CPU")
    images = {k: pipe.read_eye(0) for k, (_, pipe, _, _) in runs.items() if pipe is not None}
    floor.release()
    for pipe in pipes:
        pipe.release()
    return dict(name=scene.name, points=points, nodes=len(ids), rows=rows, images=images,
                seconds=time.perf_counter() - t0)


def contact_sheet(results: list[dict], path: Path) -> None:
    """Left-eye image of every technique per scene, to check by eye what the numbers are for."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = [t[0] for t in TECHNIQUES]
    fig, axes = plt.subplots(len(results), len(labels), figsize=(1.6 * len(labels), 1.9 * len(results)), squeeze=False)
    for i, r in enumerate(results):
        for j, lab in enumerate(labels):
            ax = axes[i][j]
            img = r["images"][lab].astype(float) / 255
            ax.imshow(img[..., :3] * img[..., 3:] + 0.85 * (1 - img[..., 3:]))
            ax.set_xticks([])
            ax.set_yticks([])
            if i == 0:
                ax.set_title(lab, fontsize=6)
            if j == 0:
                ax.set_ylabel(r["name"].split(",")[0], fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=130)


def cpu_scaling(ctx, counts=(50, 500, 5000), frames: int = 30) -> list[dict]:
    """Render-process CPU time per frame against node count (1-point nodes: GL work stays small).

    The draw list comes front to back, as services.lod sends it; ``unsorted_ms`` is the same
    frame when the pipeline has to sort.
    """
    from services.render.pipeline import DrawItem, DrawList, PointPipeline, look_at

    out = []
    sc = Scene("cpu")
    sc.eye = np.array([500_000.0, 5_699_950.0, 20.0])
    sc.target = np.array([500_000.0, 5_700_000.0, 0.0])
    eyes = eye_views(sc, hidden=False)
    for n in counts:
        pipe = PointPipeline(ctx, (64, 64), DEFAULT | {"reverse_painter": True}, capacity_points=n * 16, max_nodes=n)
        rng = np.random.default_rng(n)
        pos = rng.normal(size=(1, 3)).astype(np.float32)
        from protocol.point_layout import SlotLayout
        sl = SlotLayout("rgba8", 1)
        buf = bytearray(sl.nbytes)
        buf[: pos.nbytes] = pos.tobytes()
        origins = rng.uniform(-100, 100, (n, 3)) + [500_000, 5_700_000, 0]
        for k in range(n):
            pipe.upload(k, "rgba8", 1, buf, origins[k], np.eye(4), 1, "rgb")
        keys = np.argsort(np.linalg.norm(origins - sc.eye, axis=1)).astype(np.int64)
        dl = DrawList(keys, np.full(n, 2.0, np.float32))
        shuffled = DrawList(rng.permutation(keys), dl.point_size_px)
        items = [DrawItem(int(k), 2.0) for k in keys]
        for _ in range(3):
            pipe.render(eyes, dl)
        prep, cpu, conv, unsorted, thread = [], [], [], [], []
        for _ in range(frames):
            r = pipe.render(eyes, dl)
            ctx.finish()
            prep.append(r["prep_ms"])
            thread.append(r["prep_thread_ms"])
            cpu.append(r["cpu_ms"])
            unsorted.append(pipe.render(eyes, shuffled)["prep_ms"])
            ctx.finish()
            t = time.perf_counter()
            DrawList.of(items)
            conv.append((time.perf_counter() - t) * 1e3)
        out.append(dict(nodes=n, prep_ms=float(np.min(prep)), prep_median_ms=float(np.median(prep)),
                        prep_thread_ms=float(np.median(thread)),
                        unsorted_ms=float(np.min(unsorted)), cpu_ms=float(np.min(cpu)), items_ms=float(np.min(conv))))
        pipe.release()
    return out


# -- report -----------------------------------------------------------------------------------
def table(results: list[dict]) -> str:
    """Markdown: per technique and scene, wall ms (best of the rounds) and CPU ms of all threads,
    each with its ratio to the default; the ratio on CPU ms is the robust one on a shared machine."""
    labels = ["bare GL_POINTS floor"] + [t[0] for t in TECHNIQUES]
    head = "| technique | " + " | ".join(r["name"].split(",")[0] + " wall / CPU ms (ratio)" for r in results) + " |"
    lines = [head, "|---|" + "---|" * len(results)]
    lines.append("| points drawn (nodes) | " + " | ".join(f"{r['points'] / 1e6:.2f}M ({r['nodes']})" for r in results) + " |")
    for lab in labels:
        cells = []
        for r in results:
            row, base = r["rows"][lab], r["rows"]["default"]
            cells.append(f"{row['ms']:.0f} ({row['ms'] / base['ms']:.2f}x) / {row['cpu_ms']:.0f} ({row['cpu_ms'] / base['cpu_ms']:.2f}x)")
        lines.append(f"| {lab} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot(results: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = [t[0] for t in TECHNIQUES]
    fig, axes = plt.subplots(1, len(results), figsize=(5 * len(results), 5), sharey=False, squeeze=False)
    for ax, r in zip(axes[0], results):
        ms = [r["rows"][lab]["cpu_ms"] for lab in labels]
        colors = ["#4477aa" if r["rows"][lab]["table"] == 1 else "#cc6677" for lab in labels]
        ax.barh(labels, ms, color=colors)
        ax.axvline(r["rows"]["bare GL_POINTS floor"]["cpu_ms"], color="k", ls="--", label="bare GL_POINTS")
        ax.axvline(r["rows"]["bare GL_POINTS floor"]["cpu_ms"] * 1.15, color="grey", ls=":", label="1.15x floor")
        ax.set_title(f"{r['name']}\n{r['points'] / 1e6:.2f}M points", fontsize=9)
        ax.set_xlabel("CPU ms / frame, all threads (llvmpipe)")
        ax.invert_yaxis()
        ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--frames", type=int, default=4, help="measured rounds (frames per technique, best of)")
    p.add_argument("--points", type=int, default=4_000_000, help="points in the synthetic outdoor cloud")
    p.add_argument("--budget", type=int, default=800_000, help="fixed point budget of scene 1 (scene 2: half)")
    p.add_argument("--scan", type=Path, default=Path(__file__).resolve().parent.parent / "data" / "vol_total.laz",
                   help="the compact real scan of scene 3 (built once into bench/cache/)")
    p.add_argument("--plot", type=Path, default=Path(__file__).resolve().parent / "out" / "render.png",
                   help="PNG plot of CPU ms per technique and scene (a second PNG shows each row's image)")
    p.add_argument("--quick", action="store_true", help="small scenes, one frame each (smoke run)")


def main(args: argparse.Namespace) -> int:
    import moderngl

    log = lambda s: print(s, flush=True)
    ctx = moderngl.create_standalone_context(backend="egl", require=450)
    log(f"pcvr bench render on {ctx.info['GL_RENDERER']}, {EYE_SIZE[0]}x{EYE_SIZE[1]} per eye")
    points, budget, frames = (args.points, args.budget, args.frames)
    if args.quick:
        points, budget, frames = 200_000, 100_000, 1
    p, c = outdoor(points)
    s1 = Scene("1: close-up, large outdoor cloud")
    tiles(s1, p, c, coarse=60.0, fine=15.0)
    s1.eye = np.array([500_000.0 + 306.0, 5_700_000.0 + 250.0, 40.0 + 1.7 + 2.0])   # in a street, eye height
    s1.target = s1.eye + np.array([0.0, 100.0, -1.0])
    s1.budget = budget
    s2 = Scene("2: zoomed out, large outdoor cloud")
    s2.__dict__.update({k: v for k, v in s1.__dict__.items() if k != "name"})
    s2.eye = np.array([500_000.0 + 300.0, 5_700_000.0 - 150.0, 40.0 + 350.0])
    s2.target = np.array([500_000.0 + 300.0, 5_700_000.0 + 300.0, 40.0])
    s2.budget = budget // 2
    scenes = [s1, s2]
    if args.scan.exists():
        s3 = real_scan(args.scan)
        if args.quick:
            s3.budget = 100_000
        scenes.append(s3)
    results = []
    for scene in scenes:
        log(f"{scene.name}")
        results.append(run_scene(ctx, scene, frames, log))
        log(f"  ({results[-1]['seconds']:.0f} s)")
    log("early-z check (fragment-bound: 8 px points), scene 1")
    ez = run_scene(ctx, scenes[0], frames, log, techniques=[(k, 3, v) for k, v in EARLY_Z])
    scaling = cpu_scaling(ctx, frames=10 if args.quick else 30)
    log("")
    log(table(results))
    log("")
    for r in results:
        g, c = r["rows"]["GL_POINTS 1 px"], r["rows"]["compute rasterizer (1 px)"]
        log(f"{r['name']}: 1 px points, both eyes: GL_POINTS {2 * g['points'] / g['ms'] / 1e3:.1f} M points/s "
            f"({g['ms']:.1f} ms wall, {g['cpu_ms']:.1f} ms CPU), compute {2 * c['points'] / c['ms'] / 1e3:.1f} M points/s "
            f"({c['ms']:.1f} ms wall, {c['cpu_ms']:.1f} ms CPU): {g['ms'] / c['ms']:.2f}x wall, "
            f"{g['cpu_ms'] / c['cpu_ms']:.2f}x CPU")
    for r in results:
        d, f = r["rows"]["default"], r["rows"]["bare GL_POINTS floor"]
        log(f"{r['name']}: default pipeline = {d['cpu_ms'] / f['cpu_ms']:.2f}x the bare GL_POINTS floor in CPU ms "
            f"({d['ms'] / f['ms']:.2f}x wall; target <= 1.15x)")
    log("render CPU time per frame (best of 30): " + "; ".join(
        f"{s['nodes']} nodes: prep {s['prep_ms']:.2f} ms (median {s['prep_median_ms']:.2f}, thread CPU median "
        f"{s['prep_thread_ms']:.2f}, unsorted list "
        f"{s['unsorted_ms']:.2f}), render() incl. llvmpipe {s['cpu_ms']:.2f} ms, "
        f"DrawItem list -> arrays {s['items_ms']:.2f} ms" for s in scaling))
    base = ez["rows"]["8 px points"]
    log("early-z check, scene 1, 8 px points: " + "; ".join(
        f"{k} {ez['rows'][k]['cpu_ms']:.0f} ms CPU ({ez['rows'][k]['cpu_ms'] / base['cpu_ms']:.2f}x), "
        f"{ez['rows'][k]['ms']:.0f} ms wall" for k, _ in EARLY_Z))
    plot(results, args.plot)
    sheet = args.plot.with_name(args.plot.stem + "_images.png")
    contact_sheet(results, sheet)
    log(f"plot: {args.plot}; images: {sheet}")
    return 0


run = main

if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="python -m bench.render", description=__doc__.splitlines()[0])
    add_arguments(parser)
    sys.exit(main(parser.parse_args()))
