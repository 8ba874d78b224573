"""`pcvr bench lod --hold`: the dynamic budget's frame-time hold in the running system.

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

Targets across the machine's range (``--hold --targets F ...``, instead of the two runs): one
whole run on both real samples, driven only through the API as a user would. It measures an
empty frame (``budget`` 1000: no root fits) and a full one (``budget`` ``--full-points``, 600k:
both samples whole) with the dynamic budget off, then, with it on, sets ``target_fps`` so that the
target frame time lies at each fraction F of the way from the empty to the full frame's time, lets
it settle (``--settle`` frames) and takes ``pcvr api stats --frames 90``: the median ``wall_ms`` against
the target (goal: within 5 %), with ``status.frame`` (budget, floor, limit). Last, a target below
the empty frame's time, which ``status.frame`` must report as out of reach (``budget_limit``).
"""

from __future__ import annotations

import argparse
import logging
import os
import time
from pathlib import Path

import numpy as np

from services.launcher.supervisor import stop_launcher

log = logging.getLogger("bench")


def add_hold_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("hold in the running system")
    g.add_argument(
        "--hold",
        action="store_true",
        help="measure the dynamic budget's frame-time hold in two whole runs (on / fixed) instead",
    )
    g.add_argument("--datasets", nargs="*", default=None, help="point files or datasets (default: data/vol_total.laz)")
    g.add_argument(
        "--target-fps",
        type=float,
        default=22.5,
        help="frame rate to hold; 22.5 = 90/4 is one llvmpipe reaches at scale 0.15",
    )
    g.add_argument(
        "--start-budget",
        type=int,
        default=20_000,
        help="budget at the cold start (the controller's floor is min(100k, budget / 4))",
    )
    g.add_argument(
        "--fixed-budget",
        type=int,
        default=0,
        help="budget of the fixed run (0: the dynamic run's median budget before the step)",
    )
    g.add_argument("--path", default="orbit", help="head path of the simulated HMD: orbit, flyover or a file")
    g.add_argument("--scale", type=float, default=0.15, help="fraction of the Vive's 1080x1200 per eye")
    g.add_argument("--seconds", type=float, default=25.0, help="seconds before the step, and after it")
    g.add_argument("--step", default="msaa=4", help="KEY=VALUE set through the API half way (e.g. ssao=on)")
    g.add_argument(
        "--targets",
        nargs="+",
        type=float,
        default=None,
        metavar="F",
        help="instead: targets at these fractions of the way from an empty frame's time to a full one's "
        "(e.g. 0.1 0.25 0.5 0.75 0.9), on both samples by default",
    )
    g.add_argument("--full-points", type=int, default=600_000, help="--targets: the full frame's budget")
    g.add_argument(
        "--settle",
        type=int,
        default=150,
        help="--targets: frames to settle at each target before the 90 that are measured",
    )
    g.add_argument("--hold-plot", default="bench/out/lod_hold.png", help="plot path ('' for none)")
    g.add_argument("--hold-out", default="bench/out/lod_hold.json", help="JSON results")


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
        for sock, topic, addr in (
            (self.stats, M.FrameStats.TYPE, "render_pub"),
            (self.lists, M.DrawList.TYPE, "lod_pub"),
        ):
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
        from services.runtime.transport import receive

        end = time.monotonic() + seconds
        while time.monotonic() < end and not (until and until()):
            self.poller.poll(50)
            for env, _ in receive(self.stats, log):
                self.frames.append((time.monotonic(), env.body))
            for env, _ in receive(self.lists, log):
                self.budget_of[int(env.body["frame"])] = int(env.body.get("budget", 0))
            if time.monotonic() - self._load_t >= 1.0:
                self._load_t = time.monotonic()
                self.load.append(os.getloadavg()[0])

    def close(self) -> None:
        self.stats.close(0)
        self.lists.close(0)


def _hold_run(args, datasets: list[str], dynamic: bool, budget: int) -> dict:
    """One whole run from a cold start: ``args.seconds``, the step, ``args.seconds`` more."""

    from bench.live_run import run_base, start_run, wait_for_run
    from services.launcher.client import Client

    base = run_base()
    options = ["--scale", str(args.scale), "--path", args.path, "--set", f"dynamic_budget={'on' if dynamic else 'off'}"]
    options += ["--set", f"target_fps={args.target_fps}", "--set", f"budget={budget}"]
    launcher = start_run(datasets, options, base)
    probe = None
    try:
        info = wait_for_run(launcher, base)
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
        step_frame = int(probe.frames[-1][1]["frame"]) + 1  # render applies it at its next drain
        probe.pump(args.seconds)
        client.shutdown()
        launcher.wait(timeout=30)
    finally:
        if probe is not None:
            probe.close()
        stop_launcher(launcher)
    return {
        "dynamic": dynamic,
        "start_budget": budget,
        "frames": probe.frames,
        "budget_of": probe.budget_of,
        "step_frame": step_frame,
        "load": probe.load,
    }


def hold_figures(run: dict, target_fps: float, hz: float = 90.0) -> dict:
    """The hold of one run: within 5 %, late, settle and recovery, vsync slots made, budgets."""
    from services.lod.simulated import settle_index

    t = 1000.0 / target_fps
    bodies = [b for _, b in run["frames"]]
    arrival = np.array([a for a, _ in run["frames"]])
    frame = np.array([b["frame"] for b in bodies])
    wall = np.array([b["wall_ms"] for b in bodies], np.float64)
    interval = (1 + np.array([b.get("missed", 0) for b in bodies])) / hz * 1e3  # vsyncs before each frame
    budget, last = np.empty(len(bodies)), np.nan
    for i, b in enumerate(bodies):
        last = run["budget_of"].get(int(b.get("draw_list_frame", -1)), last)
        budget[i] = last
    first = int(np.argmax(np.isfinite(budget))) if np.isfinite(budget).any() else 0
    # the cold start counts from lod's first draw list (before it: processes starting, nothing drawn)
    arrival, frame, wall, interval, budget = (
        arrival[first:],
        frame[first:],
        wall[first:],
        interval[first:],
        budget[first:],
    )
    near = np.abs(wall - t) <= 0.05 * t
    hold = max(1, int(round(target_fps)))  # a second of frames
    step = int(np.searchsorted(frame, run["step_frame"]))
    out = {
        "dynamic": run["dynamic"],
        "start_budget": run["start_budget"],
        "target_ms": t,
        "frames": len(wall),
        "step_index": step,
        "frame": frame.tolist(),
        "wall_ms": wall.tolist(),
        "budget": budget.tolist(),
    }
    for name, a, b in (("before", 0, step), ("after", step, len(wall))):
        w, s = wall[a:b], settle_index(wall[a:b], t, window=15, tol=0.05, hold=hold)
        settled = s < len(w)
        span = arrival[b - 1] - arrival[a] if b - a > 1 else float("nan")
        bud = budget[a:b]
        final = float(np.median(bud[len(bud) // 2 :])) if len(bud) else float("nan")
        sb = settle_index(bud, final, window=15, tol=0.25, hold=hold) if len(bud) else 0
        out[name] = {
            "budget_settle_s": float(arrival[a + sb] - arrival[a]) if sb < len(bud) else None,
            "budget_final_median": final,
            "noise_ceiling": _best_band_fraction(w[len(w) // 5 :]),
            "frames": int(b - a),
            "within_5pct": float(near[a:b].mean()) if b > a else 0.0,
            "within_5pct_settled": float(near[a + s : b].mean()) if settled else None,
            "late": float((w > t).mean()) if b > a else 0.0,
            "late_first_second": int((w[:hold] > t).sum()),
            "settle_frames": int(s) if settled else None,
            "settle_s": float(arrival[a + s] - arrival[a]) if settled else None,
            "made_vsync_slot": float((interval[a + 1 : b] <= t + 1e-6).mean()) if b - a > 1 else 0.0,
            "fps": float((b - a - 1) / span) if span == span and span > 0 else 0.0,
            "wall_p50": float(np.median(w)) if b > a else 0.0,
            "budget_median_settled": float(np.nanmedian(budget[a + s : b]))
            if settled
            else float(np.nanmedian(budget[a:b])),
        }
    out["within_5pct"] = float(near.mean())
    out["load"] = {
        "min": min(run["load"], default=0.0),
        "mean": float(np.mean(run["load"])) if run["load"] else 0.0,
        "max": max(run["load"], default=0.0),
    }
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
        ax.set_title(
            f"{kind}: {r['within_5pct'] * 100:.0f} % of frames within 5 % of {t:.1f} ms (load {r['load']['mean']:.1f})",
            fontsize=10,
        )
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

    if args.targets:
        return main_targets(args)

    from services.launcher.scene import ensure_dataset

    sources = args.datasets or [str(ROOT / "data" / "vol_total.laz")]
    datasets = [ensure_dataset(s) for s in sources]
    t = 1000.0 / args.target_fps
    print(
        f"pcvr bench lod --hold: {', '.join(Path(s).name for s in sources)}, simulated Vive at scale {args.scale}, "
        f"path {args.path}, target {args.target_fps:g} fps = {t:.1f} ms, cold start at {args.start_budget} points, "
        f"{args.step} after {args.seconds:g} s; load {os.getloadavg()[0]:.2f}, {os.cpu_count()} cpus",
        flush=True,
    )
    results = []
    dyn = hold_figures(_hold_run(args, datasets, True, args.start_budget), args.target_fps)
    results.append(dyn)
    fixed_budget = args.fixed_budget or int(round(dyn["before"]["budget_median_settled"], -3))
    results.append(hold_figures(_hold_run(args, datasets, False, fixed_budget), args.target_fps))
    print(
        f"\n{'run':14s} {'phase':7s} {'frames':>6s} {'within 5%':>9s} {'ceiling':>7s} {'late':>6s} {'settle':>7s} "
        f"{'budget settle':>13s} {'vsync ok':>8s} {'fps':>5s} {'wall p50':>8s} {'budget':>8s}"
    )
    for r in results:
        name = "dynamic" if r["dynamic"] else f"fixed {r['budget'][-1] / 1e3:g}k"
        for ph in ("before", "after"):
            p = r[ph]
            print(
                f"{name:14s} {ph:7s} {p['frames']:>6d} {p['within_5pct'] * 100:>7.0f} % {p['noise_ceiling'] * 100:>5.0f} % "
                f"{p['late'] * 100:>4.0f} % {_fmt_s(p['settle_s']):>7s} {_fmt_s(p['budget_settle_s']):>13s} "
                f"{p['made_vsync_slot'] * 100:>6.0f} % {p['fps']:>5.1f} {p['wall_p50']:>8.1f} {p['budget_final_median'] / 1e3:>7.1f}k"
            )
    print(
        "within 5%: frames with |wall_ms - target| <= 5 %; ceiling: the most any one scaling of that phase's frame times "
        "(its last 80 %) puts in the band; settle: rolling median (15 frames) of the frame time within 5 % of the target "
        "for a second; budget settle: rolling median budget within 25 % of the phase's final median for a second; "
        "vsync ok: frames shown at the target rate or faster; budget: median over the phase's second half"
    )
    out = Path(args.hold_out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"args": {k: v for k, v in vars(args).items()}, "runs": results}, indent=1))
    plot = _hold_plot(args.hold_plot, results, args.step) if args.hold_plot else None
    d, f = results
    print("\n== headline ==")
    print(
        f"target {args.target_fps:g} fps ({t:.1f} ms), {args.path} over {', '.join(Path(s).name for s in sources)}, "
        f"{args.step} switched on half way; load average {min(d['load']['min'], f['load']['min']):.1f}-"
        f"{max(d['load']['max'], f['load']['max']):.1f}"
    )
    for r, name in ((d, "dynamic budget"), (f, f"fixed budget {fixed_budget / 1e3:g}k")):
        b, a = r["before"], r["after"]
        print(
            f"{name}: within 5 % of target {r['within_5pct'] * 100:.0f} % of frames (before the step "
            f"{b['within_5pct'] * 100:.0f} %, after {a['within_5pct'] * 100:.0f} %), late {b['late'] * 100:.0f} % / "
            f"{a['late'] * 100:.0f} %; frame time settled from cold {_fmt_s(b['settle_s'])}, after the step "
            f"{_fmt_s(a['settle_s'])}; budget settled from cold {_fmt_s(b['budget_settle_s'])}, after the step "
            f"{_fmt_s(a['budget_settle_s'])}; frames at the target rate {b['made_vsync_slot'] * 100:.0f} % / "
            f"{a['made_vsync_slot'] * 100:.0f} %"
        )
    print(
        f"noise ceiling (best fraction within 5 % any budget could give, fixed run before the step): "
        f"{f['before']['noise_ceiling'] * 100:.0f} %"
    )
    print(f"results: {out}" + (f"; plot: {plot}" if plot else ""))
    return 0


def _start_run(args, datasets: list[str], settings: dict):
    """A whole run (``pcvr run``) in the background; (launcher process, run info, client)."""
    from bench.live_run import run_base, start_run, wait_for_run
    from services.launcher.client import Client

    base = run_base()
    options = ["--scale", str(args.scale), "--path", args.path]
    for k, v in settings.items():
        options += ["--set", f"{k}={v}"]
    launcher = start_run(datasets, options, base)
    info = wait_for_run(launcher, base, timeout=120)
    if info is None:
        stop_launcher(launcher)
        raise RuntimeError(f"the run did not start (pcvr run exited with {launcher.poll()})")
    return launcher, info, Client(info, timeout=60)


def _wait_frames(client, frames: int) -> None:
    """Until render has drawn ``frames`` more frames: a settle counted in frames is the same number
    of controller updates whatever the frame rate (seconds give a slow target a few dozen)."""
    first = client.stats(1, past=True).last_frame or 0
    while (client.stats(1, past=True).last_frame or 0) < first + frames:
        time.sleep(0.2)


def _median_wall(client, frames: int = 90, spread: list | None = None) -> tuple[float, dict]:
    """The median ``wall_ms`` of the next ``frames`` frames: waits for them, then ``stats --past``
    (a slow frame rate outlasts the wait a plain ``stats`` grants)."""
    _wait_frames(client, frames)
    reply = client.stats(frames, past=True)
    if spread is not None:
        spread.append(float(reply.wall_ms["p95"]) / float(reply.wall_ms["p50"]))
    return float(reply.wall_ms["p50"]), dict(reply.frame)


def targets_figures(empty_ms: float, full_ms: float, rows: list[dict]) -> dict:
    """The sweep's headline: worst and median |error| of the median frame time against the target."""
    errors = [abs(r["error"]) for r in rows]
    return {
        "empty_ms": empty_ms,
        "full_ms": full_ms,
        "targets": len(rows),
        "within_5pct": sum(e <= 0.05 for e in errors),
        "worst_error": max(errors, default=float("nan")),
        "median_error": float(np.median(errors)) if errors else float("nan"),
    }


def _targets_plot(path: str, empty_ms: float, full_ms: float, rows: list[dict]) -> str | None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    fig, ax = plt.subplots(figsize=(7, 5), dpi=90)
    t = np.array([r["target_ms"] for r in rows])
    m = np.array([r["wall_p50"] for r in rows])
    lim = [0, max(full_ms, m.max(initial=0)) * 1.15]
    ax.fill_between(lim, [v * 0.95 for v in lim], [v * 1.05 for v in lim], color="g", alpha=0.2, label="target +-5 %")
    ax.plot(lim, lim, color="g", lw=0.8)
    ax.axvline(empty_ms, color="0.5", ls=":", label=f"empty frame {empty_ms:.1f} ms")
    ax.axvline(full_ms, color="0.3", ls="--", label=f"full frame {full_ms:.1f} ms")
    ax.plot(t, m, "o", color="tab:blue", label="median wall_ms of 90 frames")
    for r in rows:
        ax.annotate(
            f"{r['budget'] / 1e3:.0f}k",
            (r["target_ms"], r["wall_p50"]),
            fontsize=7,
            xytext=(4, -10),
            textcoords="offset points",
        )
    ax.set_xlim(lim)
    ax.set_ylim(lim)
    ax.set_xlabel("target frame time [ms]")
    ax.set_ylabel("median frame time [ms]")
    ax.set_title("dynamic budget: held frame time against the target (labels: budget)", fontsize=10)
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def main_targets(args: argparse.Namespace) -> int:
    """Targets across the range from an empty frame to a full one, through the API (see module doc)."""
    import json

    from services.launcher.scene import ensure_dataset

    sources = args.datasets or [str(ROOT / "data" / n) for n in ("vol_total.laz", "autzen_trim.laz")]
    datasets = [ensure_dataset(s) for s in sources]
    print(
        f"pcvr bench lod --hold --targets: {', '.join(Path(s).name for s in sources)}, simulated Vive at scale "
        f"{args.scale}, path {args.path}, settle {args.settle} frames, median of 90 frames; load "
        f"{os.getloadavg()[0]:.2f}, {os.cpu_count()} cpus",
        flush=True,
    )
    launcher, _, client = _start_run(args, datasets, {"dynamic_budget": "off", "budget": args.full_points})
    rows: list[dict] = []
    try:
        from services.launcher.client import ApiError

        deadline = time.monotonic() + 180  # everything loaded: the drawn points stop growing
        last = -1.0
        while time.monotonic() < deadline:
            time.sleep(3.0)
            try:
                pts = client.stats(10, past=True).points.get("mean")
            except ApiError:  # starting
                continue
            if pts is not None and pts == last:
                break
            last = pts
        full_ms, _ = _median_wall(client)
        full_pts = client.stats(30, past=True).points["mean"]
        client.config_set("budget", 1000)
        time.sleep(1.0)
        empty_ms, _ = _median_wall(client)
        print(f"empty frame {empty_ms:.1f} ms; full frame ({full_pts:.0f} points) {full_ms:.1f} ms", flush=True)
        client.config_set("budget", args.full_points)
        client.config_set("dynamic_budget", "on")
        print(
            f"\n{'F':>5s} {'target ms':>9s} {'fps':>6s} {'median ms':>9s} {'error':>7s} {'budget':>8s} "
            f"{'floor':>7s} {'limit':>6s} {'load':>5s} {'p95/p50':>7s}",
            flush=True,
        )
        for f in args.targets:
            target_ms = empty_ms + f * (full_ms - empty_ms)
            client.config_set("target_fps", round(1000.0 / target_ms, 3))
            _wait_frames(client, args.settle)
            spread: list = []
            p50, frame = _median_wall(client, spread=spread)
            row = {
                "fraction": f,
                "target_ms": target_ms,
                "target_fps": 1000.0 / target_ms,
                "wall_p50": p50,
                "error": p50 / target_ms - 1.0,
                "budget": frame.get("budget"),
                "floor": frame.get("budget_floor"),
                "limit": frame.get("budget_limit"),
                "load": os.getloadavg()[0],
                "p95_over_p50": spread[0],
            }
            rows.append(row)
            print(
                f"{f:>5.2f} {target_ms:>9.1f} {row['target_fps']:>6.1f} {p50:>9.1f} {row['error'] * 100:>+6.1f}% "
                f"{row['budget'] or 0:>8d} {row['floor'] or 0:>7d} {row['limit'] or '-':>6s} {row['load']:>5.1f} {row['p95_over_p50']:>7.2f}",
                flush=True,
            )
        unreachable_fps = min(240.0, 2000.0 / empty_ms)  # half the empty frame's time
        client.config_set("target_fps", round(unreachable_fps, 3))
        _wait_frames(client, min(args.settle, 60))
        frame = dict(client.status().frame)
        client.shutdown()
        launcher.wait(timeout=30)
    finally:
        stop_launcher(launcher)
    head = targets_figures(empty_ms, full_ms, rows)
    out = Path(args.hold_out)
    out.parent.mkdir(parents=True, exist_ok=True)
    result = {
        "args": vars(args),
        "headline": head,
        "rows": rows,
        "unreachable": {"target_fps": unreachable_fps, "frame": frame},
    }
    out.write_text(json.dumps(result, indent=1, default=str))
    plot = _targets_plot(args.hold_plot, empty_ms, full_ms, rows) if args.hold_plot else None
    print(
        f"unreachable target {unreachable_fps:.0f} fps: status.frame budget_limit={frame.get('budget_limit')!r}, "
        f"target_reachable={frame.get('target_reachable')}: {frame.get('budget_limit_reason')}"
    )
    print("\n== headline ==")
    print(
        f"{head['within_5pct']} of {head['targets']} targets between an empty frame ({empty_ms:.1f} ms) and a "
        f"{full_pts / 1e3:.0f}k-point frame ({full_ms:.1f} ms) held within 5 % (median of 90 frames); worst error "
        f"{head['worst_error'] * 100:.1f} %, median {head['median_error'] * 100:.1f} %"
    )
    print(f"results: {out}" + (f"; plot: {plot}" if plot else ""))
    return 0
