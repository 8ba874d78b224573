"""The render process's CPU time per frame against the number of nodes drawn, for `pcvr bench render`.

Why apart from the technique sweep: there the GPU work of millions of points hides the per-node
CPU cost (matrices, sorting, the draw list); here every node holds one point, so what is measured
is the render loop's own work at 50..5,000 nodes, the scale services.lod sends.
"""

from __future__ import annotations

import time

import numpy as np

from bench.render_scenes import Scene, eye_views
from bench.render_sweep import DEFAULT


def cpu_scaling(ctx, counts=(50, 500, 5000), frames: int = 30) -> list[dict]:
    """Render-process CPU time per frame against node count (1-point nodes: GL work stays small).

    The draw list comes front to back, as services.lod sends it; ``unsorted_ms`` is the same
    frame when the pipeline has to sort.
    """
    from services.render.pipeline import PointPipeline
    from services.render.point_renderer import NodeDraw, NodeDraws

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
        dl = NodeDraws(keys, np.full(n, 2.0, np.float32))
        shuffled = NodeDraws(rng.permutation(keys), dl.point_size_px)
        items = [NodeDraw(int(k), 2.0) for k in keys]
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
            NodeDraws.of(items)
            conv.append((time.perf_counter() - t) * 1e3)
        out.append(
            dict(
                nodes=n,
                prep_ms=float(np.min(prep)),
                prep_median_ms=float(np.median(prep)),
                prep_thread_ms=float(np.median(thread)),
                unsorted_ms=float(np.min(unsorted)),
                cpu_ms=float(np.min(cpu)),
                items_ms=float(np.min(conv)),
            )
        )
        pipe.release()
    return out
