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

Hold in the running system (``--hold``, instead of the above): two whole runs (launcher, loader,
lod, render, interaction; simulated Vive on this machine's GL) on a real sample, one with the
dynamic budget on and one with a fixed budget, each from a cold start (nothing loaded, the head
on a built-in path from the first frame) and with a costly technique switched on through the
API half way (``--step``, default ``msaa=4``). It subscribes to render's ``frame_stats`` (the
frame time the controller sees: ``wall_ms``, pose -> submit done) and to lod's ``draw_list``
(the budget each frame's selection used), and reports the fraction of frames within 5 % of the
target frame time, late frames, the settle time from the cold start and after the step (rolling
median of 15 frames within 5 % of the target for a second), the frames that made their vsync
slot, and the load average. llvmpipe cannot hold 90 Hz at any budget, so the target is one it
can reach (``--target-fps``, default 22.5 = 90/4: a frame within it is shown every 4th vsync).
Plot: frame time and budget against frame number, target band shaded (``--hold-plot``).
"""
from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

DEFAULT_SIZES = (1_000, 10_000, 100_000, 1_000_000)
GPU_POINTS = 20_000_000


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--sizes", type=lambda s: tuple(int(float(v)) for v in s.split(",")), default=DEFAULT_SIZES,
                        help="hierarchy sizes in nodes, comma separated")
    parser.add_argument("--frames", type=int, default=300, help="timed frames per size and budget")
    parser.add_argument("--warmup", type=int, default=40, help="untimed frames first (loading from nothing)")
    parser.add_argument("--budget", type=int, default=3_000_000, help="point budget of the main run")
    parser.add_argument("--min-node-px", type=float, default=8.0)
    parser.add_argument("--quick", action="store_true", help="sizes up to 100k, fewer frames")
    parser.add_argument("--plot", default="bench/out/lod.png", help="plot path ('' for none)")
    parser.add_argument("--seed", type=int, default=0)
    g = parser.add_argument_group("hold in the running system")
    g.add_argument("--hold", action="store_true",
                   help="measure the dynamic budget's frame-time hold in two whole runs (on / fixed) instead")
    g.add_argument("--datasets", nargs="*", default=None, help="point files or datasets (default: data/vol_total.laz)")
    g.add_argument("--target-fps", type=float, default=22.5,
                   help="frame rate to hold; 22.5 = 90/4 is one llvmpipe reaches at scale 0.15")
    g.add_argument("--start-budget", type=int, default=20_000,
                   help="budget at the cold start (the controller's floor is min(100k, budget / 4))")
    g.add_argument("--fixed-budget", type=int, default=0,
                   help="budget of the fixed run (0: the dynamic run's median budget before the step)")
    g.add_argument("--path", default="orbit", help="head path of the simulated HMD: orbit, flyover or a file")
    g.add_argument("--scale", type=float, default=0.15, help="fraction of the Vive's 1080x1200 per eye")
    g.add_argument("--seconds", type=float, default=25.0, help="seconds before the step, and after it")
    g.add_argument("--step", default="msaa=4", help="KEY=VALUE set through the API half way (e.g. ssao=on)")
    g.add_argument("--hold-plot", default="bench/out/lod_hold.png", help="plot path ('' for none)")
    g.add_argument("--hold-out", default="bench/out/lod_hold.json", help="JSON results")


def _path(frames: int):
    """Head poses at 90 Hz: a 30 m high flight at 30 m/s across the terrain, the head turning
    30 degrees a second and nodding."""
    for i in range(frames):
        t = i / 90.0
        pos = (1500.0 + 21.2 * t, 1500.0 + 21.2 * t, 30.0)
        yield pos, 45.0 + 30.0 * t, -12.0 + 6.0 * math.sin(0.7 * t)


def bench_selection(n_nodes: int, budget: int, frames: int, warmup: int, min_node_px: float, seed: int,
                    max_seconds: float = 30.0):
    from services.lod import CloudView, SelectionRequest, select, stereo_eyes, terrain_nodes
    from services.lod.scene import clear_cache

    nodes = terrain_nodes(n_nodes, seed=seed)
    cv = CloudView("terrain", nodes)
    clear_cache()
    own = nodes.own_count
    gpu_points = max(GPU_POINTS, 2 * budget)   # a GPU that holds twice what one frame draws
    mask = np.zeros(len(nodes), bool)          # the loader's state: what is resident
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
    return {"nodes": n_nodes, "budget": budget, "p50": float(np.percentile(t, 50)), "p95": float(np.percentile(t, 95)),
            "cpu_p50": float(np.percentile(ct, 50)), "cpu_p95": float(np.percentile(ct, 95)),
            "max": float(t.max()), "mean": float(t.mean()), "cold_ms": float(cold_ms), "frames": len(t),
            "visited": float(np.mean(visited)), "drawn": float(np.mean(drawn)), "points": float(np.mean(pts)),
            "resident": int(mask.sum())}


def bench_controller(latency: int, seed: int = 0):
    from services.lod.budget import BudgetController
    from services.lod.simulated import SimulatedRenderer, run_hold

    c = BudgetController(initial_budget=500_000)      # far from the ~2.9M that holds 90 Hz
    r = SimulatedRenderer(base_ms=2.0, ns_per_point=3.0, jitter=0.015, latency=latency, seed=seed)
    h = run_hold(c, r, frames=1800, step_at=900, step_scale=2.0)
    return h, c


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


# ---- hold in the running system --------------------------------------------------------------

ROOT = Path(__file__).resolve().parents[1]


class _RunProbe:
    """Every frame_stats of a run (arrival time, body), the budget of each draw list, the load average."""

    def __init__(self, info):
        import zmq
        from protocol import messages as M
        ctx = zmq.Context.instance()
        self.zmq = zmq
        self.stats = ctx.socket(zmq.SUB)
        self.lists = ctx.socket(zmq.SUB)
        for sock, topic, addr in ((self.stats, M.FrameStats.TYPE, "render_pub"), (self.lists, M.DrawList.TYPE, "lod_pub")):
            sock.setsockopt(zmq.RCVHWM, 100_000)
            sock.setsockopt(zmq.LINGER, 0)
            sock.setsockopt(zmq.SUBSCRIBE, topic.encode())
            sock.connect(info.addresses[addr])
        self.poller = zmq.Poller()
        self.poller.register(self.stats, zmq.POLLIN)
        self.poller.register(self.lists, zmq.POLLIN)
        self.frames: list[tuple[float, dict]] = []
        self.budget_of: dict[int, int] = {}
        self.load: list[float] = []
        self._load_t = 0.0

    def pump(self, seconds: float, until=None) -> None:
        from protocol.transport import drain
        end = time.monotonic() + seconds
        while time.monotonic() < end and not (until and until()):
            self.poller.poll(50)
            for env in drain(self.stats):
                self.frames.append((time.monotonic(), env.body))
            for env in drain(self.lists):
                self.budget_of[int(env.body["frame"])] = int(env.body.get("budget", 0))
            if time.monotonic() - self._load_t >= 1.0:
                self._load_t = time.monotonic()
                self.load.append(os.getloadavg()[0])

    def close(self) -> None:
        self.stats.close(0)
        self.lists.close(0)


def _hold_run(args, datasets: list[str], dynamic: bool, budget: int) -> dict:
    """One whole run from a cold start: ``args.seconds``, the step, ``args.seconds`` more."""
    import signal
    import subprocess
    from protocol.addresses import find_runs
    from services.launcher.client import Client

    base = Path(os.environ.get("PCVR_RUN_BASE") or f"/tmp/pcvr-bench-{os.getuid()}")
    cmd = [sys.executable, "-m", "services.launcher.cli", "run", *datasets, "--scale", str(args.scale), "--quiet",
           "--path", args.path, "--run-base", str(base), "--set", f"dynamic_budget={'on' if dynamic else 'off'}",
           "--set", f"target_fps={args.target_fps}", "--set", f"budget={budget}"]
    launcher = subprocess.Popen(cmd, cwd=ROOT, start_new_session=True)
    probe = None
    try:
        deadline = time.monotonic() + 90
        info = None
        while info is None and time.monotonic() < deadline:
            info = next((r for r in find_runs(base) if r.launcher_pid == launcher.pid and "render" in r.pids), None)
            time.sleep(0.05)
        if info is None:
            raise RuntimeError("the run did not start")
        probe = _RunProbe(info)
        client = Client(info, timeout=60)
        probe.pump(90, until=lambda: bool(probe.frames))
        if not probe.frames:
            raise RuntimeError("no frames from render")
        probe.pump(args.seconds)
        key, _, value = args.step.partition("=")
        client.config_set(key.strip(), value.strip())
        probe.pump(0.0)
        step_frame = int(probe.frames[-1][1]["frame"]) + 1        # render applies it at its next drain
        probe.pump(args.seconds)
        client.shutdown()
        launcher.wait(timeout=30)
    finally:
        if probe is not None:
            probe.close()
        if launcher.poll() is None:
            launcher.send_signal(signal.SIGTERM)
            try:
                launcher.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(launcher.pid, signal.SIGKILL)
    return {"dynamic": dynamic, "start_budget": budget, "frames": probe.frames, "budget_of": probe.budget_of,
            "step_frame": step_frame, "load": probe.load}


def hold_figures(run: dict, target_fps: float, hz: float = 90.0) -> dict:
    """The hold of one run: within 5 %, late, settle and recovery, vsync slots made, budgets."""
    from services.lod.simulated import settle_index

    t = 1000.0 / target_fps
    bodies = [b for _, b in run["frames"]]
    arrival = np.array([a for a, _ in run["frames"]])
    frame = np.array([b["frame"] for b in bodies])
    wall = np.array([b["wall_ms"] for b in bodies], np.float64)
    interval = (1 + np.array([b.get("missed", 0) for b in bodies])) / hz * 1e3   # vsyncs before each frame
    budget, last = np.empty(len(bodies)), np.nan
    for i, b in enumerate(bodies):
        last = run["budget_of"].get(int(b.get("draw_list_frame", -1)), last)
        budget[i] = last
    first = int(np.argmax(np.isfinite(budget))) if np.isfinite(budget).any() else 0
    # the cold start counts from lod's first draw list (before it: processes starting, nothing drawn)
    arrival, frame, wall, interval, budget = arrival[first:], frame[first:], wall[first:], interval[first:], budget[first:]
    near = np.abs(wall - t) <= 0.05 * t
    hold = max(1, int(round(target_fps)))                    # a second of frames
    step = int(np.searchsorted(frame, run["step_frame"]))
    out = {"dynamic": run["dynamic"], "start_budget": run["start_budget"], "target_ms": t, "frames": len(wall), "step_index": step,
           "frame": frame.tolist(), "wall_ms": wall.tolist(), "budget": budget.tolist()}
    for name, a, b in (("before", 0, step), ("after", step, len(wall))):
        w, s = wall[a:b], settle_index(wall[a:b], t, window=15, tol=0.05, hold=hold)
        settled = s < len(w)
        span = arrival[b - 1] - arrival[a] if b - a > 1 else float("nan")
        bud = budget[a:b]
        final = float(np.median(bud[len(bud) // 2:])) if len(bud) else float("nan")
        sb = settle_index(bud, final, window=15, tol=0.25, hold=hold) if len(bud) else 0
        out[name] = {
            "budget_settle_s": float(arrival[a + sb] - arrival[a]) if sb < len(bud) else None,
            "budget_final_median": final,
            "noise_ceiling": _best_band_fraction(w[len(w) // 5:]),
            "frames": int(b - a), "within_5pct": float(near[a:b].mean()) if b > a else 0.0,
            "within_5pct_settled": float(near[a + s:b].mean()) if settled else None,
            "late": float((w > t).mean()) if b > a else 0.0,
            "late_first_second": int((w[:hold] > t).sum()),
            "settle_frames": int(s) if settled else None,
            "settle_s": float(arrival[a + s] - arrival[a]) if settled else None,
            "made_vsync_slot": float((interval[a + 1:b] <= t + 1e-6).mean()) if b - a > 1 else 0.0,
            "fps": float((b - a - 1) / span) if span == span and span > 0 else 0.0,
            "wall_p50": float(np.median(w)) if b > a else 0.0,
            "budget_median_settled": float(np.nanmedian(budget[a + s:b])) if settled else float(np.nanmedian(budget[a:b])),
        }
    out["within_5pct"] = float(near.mean())
    out["load"] = {"min": min(run["load"], default=0.0), "mean": float(np.mean(run["load"])) if run["load"] else 0.0,
                   "max": max(run["load"], default=0.0)}
    return out


def _best_band_fraction(wall: np.ndarray, tol: float = 0.05) -> float:
    """The largest fraction of these frame times that any one scale factor puts within +-tol of a
    target: what a perfect controller could reach against this run's frame-to-frame spread (the
    machine's contention, the view changing), whatever its budget."""
    if not len(wall):
        return 0.0
    lw = np.sort(np.log(np.asarray(wall, np.float64)))
    j = np.searchsorted(lw, lw + np.log((1 + tol) / (1 - tol)), side="right")
    return float(np.max(j - np.arange(len(lw))) / len(lw))


def _hold_plot(path: str, results: list[dict], step: str) -> str | None:
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    fig, axes = plt.subplots(len(results), 1, figsize=(11, 3.6 * len(results)), dpi=90, squeeze=False)
    for ax, r in zip(axes[:, 0], results):
        t = r["target_ms"]
        f = np.asarray(r["frame"]) - r["frame"][0]
        ax.axhspan(0.95 * t, 1.05 * t, color="g", alpha=0.2, label="target +-5 %")
        ax.plot(f, r["wall_ms"], lw=0.6, color="tab:blue", label="frame time (wall_ms)")
        if r["step_index"] < len(f):
            ax.axvline(f[r["step_index"]], color="r", lw=0.9, ls=":", label=f"{step} on")
        ax.set_ylim(0, 3 * t)
        ax.set_xlabel("frame")
        ax.set_ylabel("ms")
        b2 = ax.twinx()
        b2.plot(f, np.asarray(r["budget"]) / 1e3, color="tab:orange", lw=0.9, label="budget")
        b2.set_ylabel("budget [k points]")
        b2.set_ylim(0, None)
        kind = "dynamic budget" if r["dynamic"] else f"fixed budget {r['start_budget'] / 1e3:g}k"
        ax.set_title(f"{kind}: {r['within_5pct'] * 100:.0f} % of frames within 5 % of {t:.1f} ms "
                     f"(load {r['load']['mean']:.1f})", fontsize=10)
        h1, l1 = ax.get_legend_handles_labels()
        h2, l2 = b2.get_legend_handles_labels()
        ax.legend(h1 + h2, l1 + l2, fontsize=7, loc="upper left")
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def _fmt_s(v) -> str:
    return "never" if v is None else f"{v:.1f} s"


def main_hold(args: argparse.Namespace) -> int:
    import json
    from services.launcher.scene import ensure_dataset

    sources = args.datasets or [str(ROOT / "data" / "vol_total.laz")]
    datasets = [ensure_dataset(s) for s in sources]
    t = 1000.0 / args.target_fps
    print(f"pcvr bench lod --hold: {', '.join(Path(s).name for s in sources)}, simulated Vive at scale {args.scale}, "
          f"path {args.path}, target {args.target_fps:g} fps = {t:.1f} ms, cold start at {args.start_budget} points, "
          f"{args.step} after {args.seconds:g} s; load {os.getloadavg()[0]:.2f}, {os.cpu_count()} cpus", flush=True)
    results = []
    dyn = hold_figures(_hold_run(args, datasets, True, args.start_budget), args.target_fps)
    results.append(dyn)
    fixed_budget = args.fixed_budget or int(round(dyn["before"]["budget_median_settled"], -3))
    results.append(hold_figures(_hold_run(args, datasets, False, fixed_budget), args.target_fps))
    print(f"\n{'run':14s} {'phase':7s} {'frames':>6s} {'within 5%':>9s} {'ceiling':>7s} {'late':>6s} {'settle':>7s} "
          f"{'budget settle':>13s} {'vsync ok':>8s} {'fps':>5s} {'wall p50':>8s} {'budget':>8s}")
    for r in results:
        name = "dynamic" if r["dynamic"] else f"fixed {r['budget'][-1] / 1e3:g}k"
        for ph in ("before", "after"):
            p = r[ph]
            print(f"{name:14s} {ph:7s} {p['frames']:>6d} {p['within_5pct'] * 100:>7.0f} % {p['noise_ceiling'] * 100:>5.0f} % "
                  f"{p['late'] * 100:>4.0f} % {_fmt_s(p['settle_s']):>7s} {_fmt_s(p['budget_settle_s']):>13s} "
                  f"{p['made_vsync_slot'] * 100:>6.0f} % {p['fps']:>5.1f} {p['wall_p50']:>8.1f} {p['budget_final_median'] / 1e3:>7.1f}k")
    print("within 5%: frames with |wall_ms - target| <= 5 %; ceiling: the most any one scaling of that phase's frame times "
          "(its last 80 %) puts in the band; settle: rolling median (15 frames) of the frame time within 5 % of the target "
          "for a second; budget settle: rolling median budget within 25 % of the phase's final median for a second; "
          "vsync ok: frames shown at the target rate or faster; budget: median over the phase's second half")
    out = Path(args.hold_out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"args": {k: v for k, v in vars(args).items()}, "runs": results}, indent=1))
    plot = _hold_plot(args.hold_plot, results, args.step) if args.hold_plot else None
    d, f = results
    print("\n== headline ==")
    print(f"target {args.target_fps:g} fps ({t:.1f} ms), {args.path} over {', '.join(Path(s).name for s in sources)}, "
          f"{args.step} switched on half way; load average {min(d['load']['min'], f['load']['min']):.1f}-"
          f"{max(d['load']['max'], f['load']['max']):.1f}")
    for r, name in ((d, "dynamic budget"), (f, f"fixed budget {fixed_budget / 1e3:g}k")):
        b, a = r["before"], r["after"]
        print(f"{name}: within 5 % of target {r['within_5pct'] * 100:.0f} % of frames (before the step "
              f"{b['within_5pct'] * 100:.0f} %, after {a['within_5pct'] * 100:.0f} %), late {b['late'] * 100:.0f} % / "
              f"{a['late'] * 100:.0f} %; frame time settled from cold {_fmt_s(b['settle_s'])}, after the step "
              f"{_fmt_s(a['settle_s'])}; budget settled from cold {_fmt_s(b['budget_settle_s'])}, after the step "
              f"{_fmt_s(a['budget_settle_s'])}; frames at the target rate {b['made_vsync_slot'] * 100:.0f} % / "
              f"{a['made_vsync_slot'] * 100:.0f} %")
    print(f"noise ceiling (best fraction within 5 % any budget could give, fixed run before the step): "
          f"{f['before']['noise_ceiling'] * 100:.0f} %")
    print(f"results: {out}" + (f"; plot: {plot}" if plot else ""))
    return 0


def main(args: argparse.Namespace) -> int:
    if getattr(args, "hold", False):
        return main_hold(args)
    sizes = tuple(s for s in args.sizes if s <= 100_000) if args.quick else tuple(args.sizes)
    frames = min(args.frames, 100) if args.quick else args.frames
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"pcvr bench lod: {platform.processor() or platform.machine()}, {os.cpu_count()} cpus, load {load:.2f}, "
          f"python {platform.python_version()}, {frames} timed frames after {args.warmup} warm-up frames per run; "
          "ms = wall time of one select() for both eyes, cpu = its thread CPU time (immune to other processes)")
    # compile the kernels before timing anything (numba caches them on disk afterwards)
    t0 = time.perf_counter()
    bench_selection(31, args.budget, 2, 1, args.min_node_px, args.seed)
    print(f"kernel compile/load: {(time.perf_counter() - t0) * 1e3:.0f} ms (once per process)")
    rows = []
    header = (f"{'nodes':>9} {'budget':>7} {'p50 ms':>8} {'p95 ms':>8} {'max ms':>8} {'cpu p50':>8} {'cpu p95':>8} {'cold ms':>8} "
              f"{'visited':>8} {'drawn':>7} {'pts drawn':>10} {'frames':>6}")
    print(header)
    for budget in (args.budget, 10 * args.budget, 500_000_000):
        for n in sizes:
            r = bench_selection(n, budget, frames, args.warmup, args.min_node_px, args.seed)
            rows.append(r)
            print(f"{n:>9} {budget / 1e6:>6g}M {r['p50']:>8.3f} {r['p95']:>8.3f} {r['max']:>8.3f} "
                  f"{r['cpu_p50']:>8.3f} {r['cpu_p95']:>8.3f} {r['cold_ms']:>8.1f} "
                  f"{r['visited']:>8.0f} {r['drawn']:>7.0f} {r['points'] / 1e6:>9.2f}M {r['frames']:>6}", flush=True)
    main_rows = [r for r in rows if r["budget"] == args.budget]
    print("headline (budget %gM): " % (args.budget / 1e6) + ", ".join(
        f"{r['nodes']:,} nodes p50 {r['p50']:.3f} ms / p95 {r['p95']:.3f} ms (cpu {r['cpu_p50']:.3f} / {r['cpu_p95']:.3f})"
        for r in main_rows))
    print(f"load average after the runs: {os.getloadavg()[0]:.2f}" if hasattr(os, "getloadavg") else "")
    print("controller (simulated renderer: 2 ms + 3 ns/point, 1.5 % jitter, cost x2 at frame 900 of 1800):")
    hold1 = ctl1 = None
    for latency in (1, 2):
        h, c = bench_controller(latency, args.seed)
        if latency == 1:
            hold1, ctl1 = h, c
        s = h.summary()
        late_step = int(np.sum(h.frame_ms[h.step_at:h.step_at + 30] > c.target_ms))
        print(f"  latency {latency}: within 5 % of target {s['within_5pct'] * 100:.1f} % of frames "
              f"({s['within_5pct_settled'] * 100:.1f} % once settled), late {s['late_fraction'] * 100:.1f} %, "
              f"settle {s['settle_frames']} frames from 0.5M, after the step {s['resettle_frames']} frames "
              f"({late_step} late frames in the 30 after it)")
    if args.plot:
        out = _plot(args.plot, rows, hold1, ctl1)
        if out:
            print(f"plot: {out}")
    return 0


run = main


if __name__ == "__main__":
    p = argparse.ArgumentParser(prog="python -m bench.lod", description=__doc__.splitlines()[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    add_arguments(p)
    sys.exit(main(p.parse_args()))
