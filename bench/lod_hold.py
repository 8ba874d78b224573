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
whole run on both real samples, driven only through the API as a user would. Its references are
an empty frame (``budget`` 1000: no root fits), the floor's frame (``budget`` the points of the
roots in view: the least the dynamic budget ever draws, so a target under its time is out of
reach) and a full one (``budget`` ``--full-points``, 600k: both samples whole), with the dynamic
budget off. They drift over a sweep (loading, other work on the machine), so they are measured
again beside every target: references, target, references, target, ..., references. Each
target is placed at its fraction F of the way from the empty to the full frame's time measured
just before it; with the dynamic budget on and ``target_fps`` set to it, the run settles
(``--settle`` frames) and ``pcvr api stats --frames 90`` gives the median ``wall_ms`` (goal:
within 5 % of the target), with ``status.frame`` (budget, floor, limit). The error is also given
against the target placed between the means of the references before and after it. Last, a
target below the empty frame's time, which ``status.frame`` must report as out of reach
(``budget_limit``). Each target's per-frame trace (frame time, points, budget) goes into
the JSON results.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import time
from pathlib import Path

import numpy as np

from bench.header import bench_header, load_average
from protocol.exit_codes import USER_ERROR
from services.launcher.supervisor import stop_launcher
from services.lod.budget import BudgetController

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
    g.add_argument(
        "--set",
        dest="hold_set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a setting of the runs (pcvr run --set), e.g. edl=off: eye-dome lighting is most of an empty "
        "frame on llvmpipe, so without it the points are most of a full one",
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
                self.load.append(load_average())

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
    for item in args.hold_set:
        options += ["--set", item]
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

    bad = next((item for item in args.hold_set if "=" not in item), None)
    if bad is not None:
        print(f"pcvr bench lod: --set {bad!r} is not KEY=VALUE (e.g. --set edl=off).", file=sys.stderr)
        return USER_ERROR
    if args.targets:
        return main_targets(args)

    from services.launcher.scene import ensure_dataset

    sources = args.datasets or [str(ROOT / "data" / "vol_total.laz")]
    datasets = [ensure_dataset(s) for s in sources]
    t = 1000.0 / args.target_fps
    bench_header(
        "pcvr bench lod --hold",
        f"{', '.join(Path(s).name for s in sources)}, simulated Vive at scale {args.scale}, path {args.path}, "
        f"target {args.target_fps:g} fps = {t:.1f} ms, cold start at {args.start_budget} points, "
        f"{args.step} after {args.seconds:g} s",
    )
    held = BudgetController(target_fps=args.target_fps, vsync_ms=1000.0 / 90.0)
    if held.on_vsync:
        print(
            f"{args.target_fps:g} fps is a vsync of 90 Hz: the dynamic budget holds {1 - held.share:.0%} of frames "
            "under its setpoint, so 'vsync ok' (frames at the target rate) is its figure, not 'within 5%'"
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
    for item in args.hold_set:
        options += ["--set", item]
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


def _median_wall(client, frames: int = 90) -> dict:
    """The next ``frames`` frames: waits for them, then ``stats --past`` (a slow frame rate outlasts
    the wait a plain ``stats`` grants). Their median ``wall_ms``, p95/p50, frame numbers, the
    controller's state and the load average."""
    _wait_frames(client, frames)
    reply = client.stats(frames, past=True)
    return {
        "wall_p50": float(reply.wall_ms["p50"]),
        "p95_over_p50": float(reply.wall_ms["p95"]) / float(reply.wall_ms["p50"]),
        "points": float(reply.points.get("mean", 0.0)),
        "first_frame": reply.first_frame,
        "last_frame": reply.last_frame,
        "frame": dict(reply.frame),
        "load": load_average(),
    }


#: frames drawn after a budget change before a reference is measured: the ones in flight still
#: carry the old draw list (the pipeline is a few frames deep)
REFERENCE_FLUSH_FRAMES = 10


def _references(client, full_points: int) -> dict:
    """An empty frame (``budget`` 1000: no root fits), the floor's frame (``budget`` the points of
    the roots in view, the least the dynamic budget draws) and a full one (``budget``
    ``full_points``), the dynamic budget off, measured now: the machine's range at this minute."""
    refs = {}
    floor = int(client.status().frame.get("budget_floor") or 1000)
    for name, budget in (("empty", 1000), ("floor", max(1000, floor)), ("full", full_points)):
        client.config_set({"dynamic_budget": "off", "budget": budget})
        _wait_frames(client, REFERENCE_FLUSH_FRAMES)
        refs[name] = _median_wall(client)
        refs[name]["budget"] = budget
    return refs


def target_between(empty_ms: float, full_ms: float, fraction: float) -> float:
    """The target frame time at ``fraction`` of the way from an empty frame's time to a full one's."""
    return empty_ms + fraction * (full_ms - empty_ms)


def target_row(fraction: float, before: dict, after: dict, held: dict) -> dict:
    """One target of the sweep: placed between the references measured just before it (the target
    that was set), and again between the mean of those and the ones measured just after it (the
    machine's range over the minutes the target was held); the error of the held median against both."""
    target_ms = target_between(before["empty"]["wall_p50"], before["full"]["wall_p50"], fraction)
    empty_mid = (before["empty"]["wall_p50"] + after["empty"]["wall_p50"]) / 2
    full_mid = (before["full"]["wall_p50"] + after["full"]["wall_p50"]) / 2
    target_mid = target_between(empty_mid, full_mid, fraction)
    frame = held["frame"]
    return {
        "fraction": fraction,
        "empty_before": before["empty"]["wall_p50"],
        "full_before": before["full"]["wall_p50"],
        "empty_after": after["empty"]["wall_p50"],
        "full_after": after["full"]["wall_p50"],
        "floor_before": before["floor"]["wall_p50"],
        "floor_after": after["floor"]["wall_p50"],
        "floor_points": before["floor"]["budget"],
        "target_ms": target_ms,
        "target_fps": 1000.0 / target_ms,
        "target_mid_ms": target_mid,
        "wall_p50": held["wall_p50"],
        "error": held["wall_p50"] / target_ms - 1.0,
        "error_mid": held["wall_p50"] / target_mid - 1.0,
        "budget": frame.get("budget"),
        "floor": frame.get("budget_floor"),
        "limit": frame.get("budget_limit"),
        "load": held["load"],
        "p95_over_p50": held["p95_over_p50"],
        "first_frame": held["first_frame"],
        "last_frame": held["last_frame"],
    }


def targets_figures(rows: list[dict]) -> dict:
    """The sweep's headline: targets within 5 %, worst and median |error| of the held median frame
    time, against the target as set and against the target between the references on both sides."""
    out: dict = {"targets": len(rows)}
    for key in ("error", "error_mid"):
        errors = [abs(r[key]) for r in rows]
        out[key] = {
            "within_5pct": sum(e <= 0.05 for e in errors),
            "worst": max(errors, default=float("nan")),
            "median": float(np.median(errors)) if errors else float("nan"),
        }
    ratios = [r[f"full_{s}"] / r[f"empty_{s}"] for r in rows for s in ("before", "after")]
    out["full_over_empty"] = (min(ratios, default=float("nan")), max(ratios, default=float("nan")))
    for ref in ("empty", "floor", "full"):
        ms = [r[f"{ref}_{s}"] for r in rows for s in ("before", "after")]
        out[f"{ref}_ms"] = (min(ms, default=float("nan")), max(ms, default=float("nan")))
    out["below_floor"] = sum(r["target_ms"] < r["floor_before"] for r in rows)
    out["above_full"] = sum(r["target_ms"] > r["full_after"] for r in rows)
    inside = [abs(r["error"]) for r in rows if r["floor_before"] <= r["target_ms"] <= r["full_after"]]
    out["inside"] = {"targets": len(inside), "within_5pct": sum(e <= 0.05 for e in inside)}
    return out


class _TraceThread:
    """Every frame_stats and draw list of the run, collected in the background while the sweep
    drives the API (the per-frame trace of each target: frame time and budget)."""

    def __init__(self, info):
        import threading

        self._stop = threading.Event()
        self._info = info
        self.probe: _RunProbe | None = None
        self._thread = threading.Thread(target=self._run, name="hold-trace", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        probe = _RunProbe(self._info)  # its sockets live in this thread
        try:
            while not self._stop.is_set():
                probe.pump(0.5)
        finally:
            probe.close()
            self.probe = probe

    def stop(self) -> _RunProbe | None:
        self._stop.set()
        self._thread.join(timeout=10)
        return self.probe


def _trace_of(probe: _RunProbe | None, first: int, last: int) -> dict:
    """Frame, wall_ms, points and budget of the frames ``first..last`` (render's frame numbers)."""
    if probe is None:
        return {}
    bodies = [b for _, b in probe.frames if first <= int(b["frame"]) <= last]
    return {k: [b.get(k) for b in bodies] for k in ("frame", "wall_ms", "points", "budget")}


def _targets_plot(path: str, head: dict, rows: list[dict]) -> str | None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    fig, ax = plt.subplots(figsize=(7, 5), dpi=90)
    t = np.array([r["target_ms"] for r in rows])
    m = np.array([r["wall_p50"] for r in rows])
    lim = [0, max(head["full_ms"][1], m.max(initial=0)) * 1.15]
    ax.fill_between(lim, [v * 0.95 for v in lim], [v * 1.05 for v in lim], color="g", alpha=0.2, label="target +-5 %")
    ax.plot(lim, lim, color="g", lw=0.8)
    lo, hi = head["empty_ms"]
    ax.axvspan(lo, hi, color="0.5", alpha=0.25, label=f"empty frame {lo:.0f}-{hi:.0f} ms")
    lo, hi = head["floor_ms"]
    ax.axvspan(lo, hi, color="tab:red", alpha=0.12, label=f"the floor's frame {lo:.0f}-{hi:.0f} ms")
    lo, hi = head["full_ms"]
    ax.axvspan(lo, hi, color="0.2", alpha=0.25, label=f"full frame {lo:.0f}-{hi:.0f} ms")
    ax.plot(t, m, "o", color="tab:blue", label="median wall_ms of 90 frames")
    for r in rows:
        ax.annotate(
            f"{(r['budget'] or 0) / 1e3:.0f}k",
            (r["target_ms"], r["wall_p50"]),
            fontsize=7,
            xytext=(4, -10),
            textcoords="offset points",
        )
    ax.set_xlim(lim)
    ax.set_ylim(lim)
    ax.set_xlabel("target frame time [ms] (placed between the references measured just before)")
    ax.set_ylabel("median frame time [ms]")
    ax.set_title("dynamic budget: held frame time against the target (labels: budget)", fontsize=10)
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def _wait_loaded(client, seconds: float = 180.0) -> None:
    """Until the drawn points stop growing at the full budget (everything in view loaded)."""
    from services.launcher.client import ApiError

    deadline = time.monotonic() + seconds
    last = -1.0
    while time.monotonic() < deadline:
        time.sleep(3.0)
        try:
            pts = client.stats(10, past=True).points.get("mean")
        except ApiError:  # starting
            continue
        if pts and pts == last:  # 0 == 0 before the first node arrives is not loaded
            return
        last = pts


def _fmt_refs(refs: dict) -> str:
    e, fl, f = refs["empty"], refs["floor"], refs["full"]
    return (
        f"references: empty {e['wall_p50']:.1f} ms (p95/p50 {e['p95_over_p50']:.2f}), floor {fl['wall_p50']:.1f} ms "
        f"({fl['budget']} points), full {f['wall_p50']:.1f} ms "
        f"({f['points']:.0f} points, p95/p50 {f['p95_over_p50']:.2f}), full/empty {f['wall_p50'] / e['wall_p50']:.1f}x; "
        f"load {f['load']:.1f}"
    )


def main_targets(args: argparse.Namespace) -> int:
    """Targets across the range from an empty frame to a full one, through the API (see module doc).

    The references drift over a sweep (loading, the machine's other work), so they are measured
    again around every target: empty, floor, full, target 1, empty, floor, full, target 2, ...,
    empty, floor, full. Each target is placed at its fraction between the references just before it, and its error is
    given against that target and against the one between the references on both sides."""
    import json

    from services.launcher.scene import ensure_dataset

    sources = args.datasets or [str(ROOT / "data" / n) for n in ("vol_total.laz", "autzen_trim.laz")]
    datasets = [ensure_dataset(s) for s in sources]
    bench_header(
        "pcvr bench lod --hold --targets",
        f"{', '.join(Path(s).name for s in sources)}, simulated Vive at scale {args.scale}, path {args.path}, "
        f"targets {' '.join(f'{f:g}' for f in args.targets)}, settle {args.settle} frames, median of 90 frames, "
        f"references (empty: budget 1000, floor: the roots in view, full: budget {args.full_points}, dynamic budget off) "
        "around every target" + (f", settings {' '.join(args.hold_set)}" if args.hold_set else ""),
    )
    launcher, info, client = _start_run(args, datasets, {"dynamic_budget": "off", "budget": args.full_points})
    trace = _TraceThread(info)
    rows: list[dict] = []
    refs_log: list[dict] = []
    probe = None
    try:
        _wait_loaded(client)
        before = _references(client, args.full_points)
        refs_log.append(before)
        print(_fmt_refs(before), flush=True)
        for f in args.targets:
            target_ms = target_between(before["empty"]["wall_p50"], before["full"]["wall_p50"], f)
            client.config_set(
                {"target_fps": round(1000.0 / target_ms, 3), "budget": args.full_points, "dynamic_budget": "on"}
            )
            _wait_frames(client, args.settle)
            held = _median_wall(client)
            after = _references(client, args.full_points)
            refs_log.append(after)
            row = target_row(f, before, after, held)
            rows.append(row)
            print(
                f"F={f:.2f}: target {row['target_ms']:.1f} ms ({row['target_fps']:.2f} fps), held median "
                f"{row['wall_p50']:.1f} ms, error {row['error'] * 100:+.1f} % (against the mean references "
                f"{row['error_mid'] * 100:+.1f} %), budget {row['budget']}, limit {row['limit'] or '-'}, "
                f"p95/p50 {row['p95_over_p50']:.2f}, load {row['load']:.1f}",
                flush=True,
            )
            print("  after: " + _fmt_refs(after), flush=True)
            before = after
        unreachable_fps = min(240.0, 2000.0 / before["empty"]["wall_p50"])  # half the empty frame's time
        client.config_set({"target_fps": round(unreachable_fps, 3), "dynamic_budget": "on"})
        _wait_frames(client, min(args.settle, 60))
        frame = dict(client.status().frame)
        client.shutdown()
        launcher.wait(timeout=30)
    finally:
        probe = trace.stop()
        stop_launcher(launcher)
    for r in rows:
        first = r["first_frame"] - args.settle if r["first_frame"] is not None else 0
        r["trace"] = _trace_of(probe, first, r["last_frame"] or first)
    head = targets_figures(rows)
    out = Path(args.hold_out)
    out.parent.mkdir(parents=True, exist_ok=True)
    result = {
        "args": vars(args),
        "headline": head,
        "rows": rows,
        "references": refs_log,
        "unreachable": {"target_fps": unreachable_fps, "frame": frame},
    }
    out.write_text(json.dumps(result, indent=1, default=str))
    plot = _targets_plot(args.hold_plot, head, rows) if args.hold_plot else None
    print(
        f"unreachable target {unreachable_fps:.0f} fps: status.frame budget_limit={frame.get('budget_limit')!r}, "
        f"target_reachable={frame.get('target_reachable')}: {frame.get('budget_limit_reason')}"
    )
    print(
        f"\n{'F':>5s} {'empty ms':>13s} {'floor ms':>13s} {'full ms':>13s} {'target ms':>9s} {'median ms':>9s} {'error':>7s} "
        f"{'err mid':>7s} {'budget':>8s} {'limit':>6s} {'p95/p50':>7s} {'load':>5s}"
    )
    for r in rows:
        print(
            f"{r['fraction']:>5.2f} {r['empty_before']:>6.1f}/{r['empty_after']:<6.1f} "
            f"{r['floor_before']:>6.1f}/{r['floor_after']:<6.1f} "
            f"{r['full_before']:>6.1f}/{r['full_after']:<6.1f} {r['target_ms']:>9.1f} {r['wall_p50']:>9.1f} "
            f"{r['error'] * 100:>+6.1f}% {r['error_mid'] * 100:>+6.1f}% {r['budget'] or 0:>8d} "
            f"{r['limit'] or '-':>6s} {r['p95_over_p50']:>7.2f} {r['load']:>5.1f}"
        )
    print(
        "empty/floor/full ms: the references (budget 1000 / the floor / the full budget) measured just before / "
        "just after the target; target: placed at F between the empty and full ones before (a target under the "
        "floor's time is out of the dynamic budget's reach: it never draws less than the roots in view); error: held median against it; err mid: against the target placed between the means of "
        "both; load: the 1-minute load average when the target's 90 frames were taken"
    )
    e, m = head["error"], head["error_mid"]
    loads = [r["load"] for r in rows]
    print("\n== headline ==")
    print(
        f"{e['within_5pct']} of {head['targets']} targets held within 5 % (median of 90 frames, against the target "
        f"as set); worst error {e['worst'] * 100:.1f} %, median {e['median'] * 100:.1f} %"
    )
    print(
        f"against the references on both sides: {m['within_5pct']} of {head['targets']} within 5 %; worst "
        f"{m['worst'] * 100:.1f} %, median {m['median'] * 100:.1f} %"
    )
    print(
        f"range: empty frame {head['empty_ms'][0]:.1f}-{head['empty_ms'][1]:.1f} ms, the floor's frame "
        f"{head['floor_ms'][0]:.1f}-{head['floor_ms'][1]:.1f} ms ({head['below_floor']} of {head['targets']} "
        f"targets under it), full frame "
        f"{head['full_ms'][0]:.1f}-{head['full_ms'][1]:.1f} ms, full/empty {head['full_over_empty'][0]:.1f}-"
        f"{head['full_over_empty'][1]:.1f}x; scale {args.scale}, path {args.path}; load average "
        f"{min(loads, default=0):.1f}-{max(loads, default=0):.1f}, {os.cpu_count()} cpus"
    )
    print(
        f"inside the range when held (over the floor's frame before, under the full frame after; "
        f"{head['above_full']} of {head['targets']} over the full frame after it): {head['inside']['within_5pct']} of "
        f"{head['inside']['targets']} targets held within 5 %"
    )
    print(f"results (per-frame traces of each target under rows[].trace): {out}" + (f"; plot: {plot}" if plot else ""))
    return 0
