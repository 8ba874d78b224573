"""`pcvr bench lod`: selection time per frame, and the budget controller's hold on a model renderer.

Selection: for each hierarchy size, a balanced kd-tree over a 4 km terrain (~10k points a node,
services.lod.synthetic), a stereo head (Vive-like frusta, 1512x1680 per eye) flying 30 m/s
30 m above the ground while turning, an instant loader (what is requested is resident next
frame) under a GPU limit of 20M points or twice the budget (evicting the selection's evict candidates, least wanted
first); the resident set is passed as ``{cloud: node-id array}``, as the runtime has it. Each frame times one ``select()`` call for both eyes, everything included (camera
arrays, resident-set conversion, traversal, sizes, orders, result arrays). Three budgets: the
default 3M points, 30M, and 500M (the config's maximum), where only detail culling stops the
traversal and its cost per visited node shows (a run stops after 30 s of frames). The first frames (loading from nothing) are
excluded; the scene build (per hierarchy, once) is reported separately.

Controller: services.lod.simulated (frame time = 2 ms + 3 ns per point, 1.5 % jitter, 1-2 frames
of latency), 20 s at 90 Hz with the per-point cost doubled half way.

Run: ``pcvr bench lod`` or ``python -m bench.lod`` (``--quick`` for sizes up to 100k).

``--hold`` measures the controller in the running system instead: see bench/lod_hold.py.
"""

from __future__ import annotations

import argparse
import math
import platform
import sys
import time
from pathlib import Path

import numpy as np

from bench.header import bench_header, load_average

DEFAULT_SIZES = (1_000, 10_000, 100_000, 1_000_000)
GPU_POINTS = 20_000_000


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--sizes",
        type=lambda s: tuple(int(float(v)) for v in s.split(",")),
        default=DEFAULT_SIZES,
        help="hierarchy sizes in nodes, comma separated",
    )
    parser.add_argument("--frames", type=int, default=300, help="timed frames per size and budget")
    parser.add_argument("--warmup", type=int, default=40, help="untimed frames first (loading from nothing)")
    parser.add_argument("--budget", type=int, default=3_000_000, help="point budget of the main run")
    parser.add_argument(
        "--min-node-px", type=float, default=8.0, help="detail culling: nodes projecting smaller are dropped"
    )
    parser.add_argument("--quick", action="store_true", help="sizes up to 100k, fewer frames")
    parser.add_argument("--plot", default="bench/out/lod.png", help="plot path ('' for none)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the synthetic hierarchies and head path jitter")
    from bench.lod_hold import add_hold_arguments

    add_hold_arguments(parser)


def _path(frames: int):
    """Head poses at 90 Hz: a 30 m high flight at 30 m/s across the terrain, the head turning
    30 degrees a second and nodding."""
    for i in range(frames):
        t = i / 90.0
        pos = (1500.0 + 21.2 * t, 1500.0 + 21.2 * t, 30.0)
        yield pos, 45.0 + 30.0 * t, -12.0 + 6.0 * math.sin(0.7 * t)


def bench_selection(
    n_nodes: int, budget: int, frames: int, warmup: int, min_node_px: float, seed: int, max_seconds: float = 30.0
):
    from services.lod import CloudView, SelectionRequest, select, stereo_eyes, terrain_nodes
    from services.lod.scene import clear_cache

    nodes = terrain_nodes(n_nodes, seed=seed)
    cv = CloudView("terrain", nodes)
    clear_cache()
    own = nodes.own_count
    gpu_points = max(GPU_POINTS, 2 * budget)  # a GPU that holds twice what one frame draws
    mask = np.zeros(len(nodes), bool)  # the loader's state: what is resident
    resident = {"terrain": np.flatnonzero(mask)}
    prev = None
    times, cpu, visited, drawn, pts = [], [], [], [], []
    cold_ms = None
    start = time.perf_counter()
    for i, (pos, yaw, pitch) in enumerate(_path(warmup + frames)):
        eyes = stereo_eyes(pos, yaw, pitch)
        req = SelectionRequest((cv,), eyes, budget, min_node_px=min_node_px, resident=resident, previous=prev)
        c0 = time.thread_time()
        t0 = time.perf_counter()
        sel = select(req)
        dt = (time.perf_counter() - t0) * 1e3
        dc = (time.thread_time() - c0) * 1e3
        if cold_ms is None:
            cold_ms = dt
        if i >= warmup:
            times.append(dt)
            cpu.append(dc)
            visited.append(sel.stats.visited)
            drawn.append(sel.stats.drawn_nodes)
            pts.append(sel.points_drawn)
            if time.perf_counter() - start > max_seconds and len(times) >= 20:
                break
        prev = sel
        # the loader's answer, visible next frame: requests become resident, and the least
        # wanted nodes go while the GPU limit is exceeded
        if len(sel.load_node):
            mask[sel.load_node] = True
            excess = int(own[mask].sum()) - gpu_points
            if excess > 0 and len(sel.evict_node):
                k = int(np.searchsorted(np.cumsum(own[sel.evict_node]), excess)) + 1
                mask[sel.evict_node[:k]] = False
            resident = {"terrain": np.flatnonzero(mask)}
    t = np.array(times)
    ct = np.array(cpu)
    return {
        "nodes": n_nodes,
        "budget": budget,
        "p50": float(np.percentile(t, 50)),
        "p95": float(np.percentile(t, 95)),
        "cpu_p50": float(np.percentile(ct, 50)),
        "cpu_p95": float(np.percentile(ct, 95)),
        "max": float(t.max()),
        "mean": float(t.mean()),
        "cold_ms": float(cold_ms),
        "frames": len(t),
        "visited": float(np.mean(visited)),
        "drawn": float(np.mean(drawn)),
        "points": float(np.mean(pts)),
        "resident": int(mask.sum()),
    }


def bench_controller(latency: int, seed: int = 0):
    from services.lod.budget import BudgetController
    from services.lod.simulated import SimulatedRenderer, run_hold

    c = BudgetController(initial_budget=500_000)  # far from the ~2.9M that holds 90 Hz
    r = SimulatedRenderer(base_ms=2.0, ns_per_point=3.0, jitter=0.015, latency=latency, seed=seed)
    h = run_hold(c, r, frames=1800, step_at=900, step_scale=2.0)
    return h, c


def contention_hold(contention: float, latency: int, jitter: float, seeds: int = 4) -> list[float]:
    """The median frame time's error against the target, one per seed, on a shared machine: a
    ``contention`` share of the frames slowed 1.3-2x by other processes (10 fps target, 17 ms +
    0.9 us/point: llvmpipe's costs at the running system's scale)."""
    from services.lod.budget import BudgetController
    from services.lod.simulated import SimulatedRenderer, run_hold

    errors = []
    for seed in range(seeds):
        c = BudgetController(target_fps=10.0, initial_budget=50_000)
        r = SimulatedRenderer(
            base_ms=17.0, ns_per_point=900.0, jitter=jitter, latency=latency, contention=contention, seed=seed
        )
        h = run_hold(c, r, frames=700, step_at=None)
        errors.append(float(np.median(h.frame_ms[200:]) / c.target_ms - 1.0))
    return errors


def _plot(path: str, rows: list[dict], hold, controller) -> str | None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4), dpi=90)
    for budget in sorted({r["budget"] for r in rows}):
        rs = [r for r in rows if r["budget"] == budget]
        x = [r["nodes"] for r in rs]
        label = f"budget {budget / 1e6:g}M"
        a.plot(x, [r["p50"] for r in rs], "o-", label=f"{label} p50")
        a.plot(x, [r["p95"] for r in rs], "s--", label=f"{label} p95")
    a.axhline(1.0, color="k", lw=0.8, ls=":", label="1 ms target")
    a.set_xscale("log")
    a.set_yscale("log")
    a.set_xlabel("hierarchy nodes")
    a.set_ylabel("select() per frame, both eyes [ms]")
    a.set_title("LoD selection time")
    a.legend(fontsize=7)
    t = controller.target_ms
    f = np.arange(len(hold.frame_ms))
    b.plot(f, hold.frame_ms, lw=0.6, label="frame time")
    b.axhspan(0.95 * t, 1.05 * t, color="g", alpha=0.15, label="target +-5 %")
    b.axvline(hold.step_at, color="r", lw=0.8, ls=":", label="cost x2")
    b.set_ylim(0, 2.2 * t)
    b.set_xlabel("frame")
    b.set_ylabel("ms")
    b2 = b.twinx()
    b2.plot(f, hold.budget / 1e6, color="tab:orange", lw=0.8, label="budget")
    b2.set_ylabel("budget [M points]")
    b.set_title("dynamic budget, simulated renderer (latency 1)")
    b.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def main(args: argparse.Namespace) -> int:
    if getattr(args, "hold", False):
        from bench.lod_hold import main_hold

        return main_hold(args)
    sizes = tuple(s for s in args.sizes if s <= 100_000) if args.quick else tuple(args.sizes)
    frames = min(args.frames, 100) if args.quick else args.frames
    bench_header(
        "pcvr bench lod",
        f"{platform.processor() or platform.machine()}, python {platform.python_version()}, {frames} timed frames "
        f"after {args.warmup} warm-up frames per run; ms = wall time of one select() for both eyes, cpu = its "
        "thread CPU time (immune to other processes)",
    )
    # compile the kernels before timing anything (numba caches them on disk afterwards)
    t0 = time.perf_counter()
    bench_selection(31, args.budget, 2, 1, args.min_node_px, args.seed)
    print(f"kernel compile/load: {(time.perf_counter() - t0) * 1e3:.0f} ms (once per process)")
    rows = []
    header = (
        f"{'nodes':>9} {'budget':>7} {'p50 ms':>8} {'p95 ms':>8} {'max ms':>8} {'cpu p50':>8} {'cpu p95':>8} {'cold ms':>8} "
        f"{'visited':>8} {'drawn':>7} {'pts drawn':>10} {'frames':>6}"
    )
    print(header)
    for budget in (args.budget, 10 * args.budget, 500_000_000):
        for n in sizes:
            r = bench_selection(n, budget, frames, args.warmup, args.min_node_px, args.seed)
            rows.append(r)
            print(
                f"{n:>9} {budget / 1e6:>6g}M {r['p50']:>8.3f} {r['p95']:>8.3f} {r['max']:>8.3f} "
                f"{r['cpu_p50']:>8.3f} {r['cpu_p95']:>8.3f} {r['cold_ms']:>8.1f} "
                f"{r['visited']:>8.0f} {r['drawn']:>7.0f} {r['points'] / 1e6:>9.2f}M {r['frames']:>6}",
                flush=True,
            )
    main_rows = [r for r in rows if r["budget"] == args.budget]
    print(
        "headline (budget %gM): " % (args.budget / 1e6)
        + ", ".join(
            f"{r['nodes']:,} nodes p50 {r['p50']:.3f} ms / p95 {r['p95']:.3f} ms (cpu {r['cpu_p50']:.3f} / {r['cpu_p95']:.3f})"
            for r in main_rows
        )
    )
    print(f"load average after the runs: {load_average():.2f}")
    print("controller (simulated renderer: 2 ms + 3 ns/point, 1.5 % jitter, cost x2 at frame 900 of 1800):")
    hold1 = ctl1 = None
    for latency in (1, 2):
        h, c = bench_controller(latency, args.seed)
        if latency == 1:
            hold1, ctl1 = h, c
        s = h.summary()
        late_step = int(np.sum(h.frame_ms[h.step_at : h.step_at + 30] > c.target_ms))
        print(
            f"  latency {latency}: within 5 % of target {s['within_5pct'] * 100:.1f} % of frames "
            f"({s['within_5pct_settled'] * 100:.1f} % once settled), late {s['late_fraction'] * 100:.1f} %, "
            f"settle {s['settle_frames']} frames from 0.5M, after the step {s['resettle_frames']} frames "
            f"({late_step} late frames in the 30 after it)"
        )
    print("controller on a shared machine (median frame time of frames 200-700 against the target, 4 seeds):")
    worst = 0.0
    for contention in (0.0, 0.1, 0.2, 0.3):
        cells = []
        for latency in (1, 3):
            for jitter in (0.05, 0.15):
                e = contention_hold(contention, latency, jitter)
                worst = max([worst] + [abs(v) for v in e]) if contention <= 0.2 else worst
                cells.append(f"lat {latency} jit {jitter:.2f}: {min(e) * 100:+.1f}..{max(e) * 100:+.1f} %")
        print(f"  contention {contention:.1f}: " + "; ".join(cells))
    print(f"  worst |error| up to contention 0.2: {worst * 100:.1f} % (goal 5 %)")
    if args.plot:
        out = _plot(args.plot, rows, hold1, ctl1)
        if out:
            print(f"plot: {out}")
    return 0


run = main


if __name__ == "__main__":
    p = argparse.ArgumentParser(
        prog="python -m bench.lod",
        description=__doc__.splitlines()[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    add_arguments(p)
    sys.exit(main(p.parse_args()))
