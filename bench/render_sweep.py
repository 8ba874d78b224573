"""The technique sweep of `pcvr bench render`: every technique of Tables 1 and 2 alone on top of
the default, against a bare GL_POINTS floor of the same points.

Why a floor and round-robin frames: the paper's claim is a ratio to the cost of rasterising the
points at all, so the floor is one plain glDrawArrays(GL_POINTS) per eye of the same points,
pre-transformed to one float32 frame; and this machine is shared, so the frames of all techniques
and the floor are interleaved and the best of the rounds is reported (interference only ever
adds time, and it then hits every row alike).
"""

from __future__ import annotations

import time

import numpy as np

from bench.render_scenes import EYE_SIZE, Scene, eye_views, select
from protocol.config import techniques_off

DEFAULT = techniques_off(dynamic_budget=False)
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
    # the second point path (DESIGN "Rendering"), against GL_POINTS at the same 1 px, and at the
    # adaptive sizes against the "adaptive pt. size" row
    ("GL_POINTS 1 px", 3, {"point_size_px": 1.0}),
    ("compute rasterizer (1 px)", 3, {"point_size_px": 1.0, "point_path": "compute"}),
    ("compute rasterizer (adaptive)", 3, {"point_size": "adaptive", "point_size_px": 1.0, "point_path": "compute"}),
)
#: (what is compared, GL_POINTS row, compute row) for the headline ratios
POINT_PATHS = (
    ("1 px", "GL_POINTS 1 px", "compute rasterizer (1 px)"),
    ("adaptive sizes", "adaptive pt. size", "compute rasterizer (adaptive)"),
)
#: the rows of ``--point-paths-only``: the default (every ratio's base) and the point-path rows
POINT_PATH_ROWS = tuple(t for t in TECHNIQUES if t[0] == "default" or any(t[0] in p[1:] for p in POINT_PATHS))


# -- measurement ------------------------------------------------------------------------------
def upload_scene(pipe, scene: Scene, ids) -> None:
    from protocol.point_layout import SlotLayout

    for i in ids:
        pos, col = scene.pos[i], scene.rgba[i]
        sl = SlotLayout("rgba8", len(pos))
        buf = bytearray(sl.nbytes)
        buf[: pos.nbytes] = pos.tobytes()
        buf[sl.position_bytes : sl.position_bytes + col.nbytes] = col.tobytes()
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
        from services.render.pipeline.node_store import attribute_words
        from services.render.pipeline.programs import ProgramCache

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
            t[:3, 3] = self.scene.eye  # float64: camera-relative points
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
    from services.render.pipeline import PointPipeline
    from services.render.point_renderer import NodeDraws

    eyes = eye_views(scene)
    ids, sizes = select(scene, eyes)
    points = int(sum(len(scene.pos[i]) for i in ids))
    order = np.random.default_rng(0).permutation(len(ids))  # "storage order"
    draws = NodeDraws(ids[order], sizes[order])
    t0 = time.perf_counter()
    floor = Floor(ctx, scene, ids, DEFAULT["point_size_px"])
    runs = {"bare GL_POINTS floor": (0, None, lambda: floor.render(eyes), [])}
    pipes = []
    for label, table, changes in techniques or TECHNIQUES:
        pipe = PointPipeline(
            ctx, EYE_SIZE, dict(DEFAULT, **changes), capacity_points=points + 1024, max_nodes=len(scene.pos) + 16
        )
        upload_scene(pipe, scene, ids[order])  # loading order: not by depth
        pipes.append(pipe)
        runs[label] = (table, pipe, (lambda p=pipe: p.render(eyes, draws)), list(pipe.notes))
    wall = {k: [] for k in runs}
    work = {k: [] for k in runs}
    gpu = {k: [] for k in runs}
    stats = {}
    for _, _, fn, _ in runs.values():  # warm-up: compile, first touch
        fn()
        ctx.finish()
    for _ in range(frames):
        for k, (_, _, fn, _) in runs.items():
            t, c = time.perf_counter(), time.process_time()
            r = fn()
            ctx.finish()
            wall[k].append((time.perf_counter() - t) * 1e3)
            work[k].append((time.process_time() - c) * 1e3)  # all threads: llvmpipe's work
            if isinstance(r, dict):
                stats[k] = r
                if r.get("gpu_ms"):
                    gpu[k].append(r["gpu_ms"])
    rows = {}
    for k, (table, _pipe, _, notes) in runs.items():
        st = stats.get(k, {"points": floor.n, "nodes": 1})
        rows[k] = dict(
            table=table,
            ms=min(wall[k]),
            median_ms=float(np.median(wall[k])),
            cpu_ms=min(work[k]),
            gpu_ms=min(gpu[k]) if gpu[k] else None,
            points=st["points"],
            nodes=st["nodes"],
            notes=notes,
        )
        log(
            f"  {k:26s} {rows[k]['ms']:8.1f} ms wall (median {rows[k]['median_ms']:.1f}), {rows[k]['cpu_ms']:8.1f} ms CPU"
        )
    point_rows = {lab for _, g, c in POINT_PATHS for lab in (g, c)}
    for k, (_, pipe, fn, _) in runs.items():  # per-stage times, in rounds of their own (each waits)
        if k in point_rows:
            pipe.profile_stages = True
            staged = [fn().get("stages_ms", {}) for _ in range(frames)]
            pipe.profile_stages = False
            rows[k]["stages_cpu_ms"] = {n: min(st[n][1] for st in staged) for n in staged[0]}
            log(f"  {k:26s} stages, CPU ms: " + ", ".join(f"{n} {v:.1f}" for n, v in rows[k]["stages_cpu_ms"].items()))
    images = {k: pipe.read_eye(0) for k, (_, pipe, _, _) in runs.items() if pipe is not None}
    floor.release()
    for pipe in pipes:
        pipe.release()
    return dict(
        name=scene.name, points=points, nodes=len(ids), rows=rows, images=images, seconds=time.perf_counter() - t0
    )
