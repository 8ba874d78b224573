"""`pcvr bench soak --minutes N`: a real run under faults for N minutes, and what it left behind.

Starts a whole run on the bundled ``data/autzen_trim.laz`` with the looping orbit head path, then,
at random moments, kills one of loader, lod, interaction and render with SIGKILL or freezes it with
SIGSTOP (SIGCONT after 1-3 s), while three API clients (each its own :class:`Client`) send a mix of
valid requests and malformed bytes. A fault waits until every service is ready again, so the
launcher's restart limit (``max_restarts`` within a minute) is not what is measured.

Reported: faults per kind and service, restarts per service, the longest gap between render's
frames within a few seconds of a fault of another service (in median frames, from render's own
count of the vsyncs each frame took, or missing frame numbers, whichever is larger: 1 is no
stall; the same figure from the frames' arrival here is printed beside it), shared-memory
segments left once the run has stopped, requests unanswered (no reply within the client's
timeout; an error reply is an answer), and launcher and render RSS at the start and the end.

The stall attributed to the fault (:func:`fault_stalls`): on a loaded machine render misses frames
without any fault, so each fault window's longest gap is set against fault-free windows of *as
many frames* (every run of that many consecutive gaps outside every fault window): the fault's
excess is its longest gap minus their median longest gap, and its lost frames (the frames its
gaps skipped) minus theirs. What noise alone gives, the excess of a fault-free window, is about 0;
the ≤ 2 frames goal is judged on the worst excess, and on how many fault windows lie beyond the
fault-free windows' 95th percentile (5 % of them would by chance).
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bench import cpu_share
from bench.live_run import add_render_niceness, render_niceness_options

ROOT = Path(__file__).resolve().parents[1]
SERVICES = ("loader", "lod", "interaction", "render")
KINDS = ("kill", "stop")
STALL_WINDOW_S = 5.0  # after a fault: the frames that tell whether render kept drawing
SLOW_FRAME_VSYNCS = 4  # a frame that took this many vsyncs or more (twice the 45 fps target's two)
MALFORMED = (
    b"{not json",
    b'{"type": "no_such_request", "id": "m1", "body": {}}',
    b'{"type": "config_set", "id": "m2"}',
    b'{"type": "stats", "id": "m3", "body": {"frames": "many"}}',
    b"\xff\xfe\x00",
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--minutes", type=float, default=10.0, help="length of the soak")
    p.add_argument("--every", type=float, default=6.0, help="mean seconds between faults (once all are ready)")
    p.add_argument("--seed", type=int, default=11, help="random seed of the fault schedule and the requests")
    p.add_argument("--scale", type=float, default=0.15, help="fraction of the Vive's 1080x1200 per eye")
    p.add_argument(
        "--services",
        nargs="+",
        choices=SERVICES,
        default=list(SERVICES),
        help="the services faults are injected into (default: all four)",
    )
    p.add_argument("--kinds", nargs="+", choices=KINDS, default=list(KINDS), help="kill (SIGKILL), stop (SIGSTOP)")
    add_render_niceness(p, "to measure what render's priority does")
    p.add_argument("--out", default=str(ROOT / "bench" / "out" / "soak.json"), help="JSON results file")


@dataclass
class Fault:
    t: float  # time.monotonic() when sent
    service: str
    kind: str  # kill | stop
    pid: int
    held_s: float = 0.0  # SIGSTOP -> SIGCONT


#: what each frame's stats keep for the worst fault windows (which part of the frame grew)
FRAME_FIELDS = ("wall_ms", "draw_ms", "cpu_ms", "drain_ms", "upload_ms", "uploads", "points", "missed")


class FrameProbe(threading.Thread):
    """Every frame_stats of the run: (arrival, frame number, render's own interval in ms), and the
    :data:`FRAME_FIELDS` of each, on its own SUB socket and thread. Render's own interval is the
    vsyncs the frame took (``1 + missed``, times ``vsync_ms``): what the headset saw. The arrival
    times also carry this process's delays (its API clients share the GIL with this thread)."""

    def __init__(self, address: str):
        super().__init__(daemon=True)
        self.address = address
        self.frames: list[tuple[float, int, float]] = []
        self.stats: list[tuple] = []
        self.halt = threading.Event()

    def run(self) -> None:
        import logging

        import zmq

        from protocol import messages as M
        from services.runtime.transport import receive

        sock = zmq.Context.instance().socket(zmq.SUB)
        sock.setsockopt(zmq.RCVHWM, 100000)
        sock.setsockopt(zmq.SUBSCRIBE, M.FrameStats.TYPE.encode())
        sock.connect(self.address)
        log = logging.getLogger("bench")
        try:
            while not self.halt.is_set():
                if sock.poll(50):
                    for env, _ in receive(sock, log):
                        b = env.body
                        vsync = float(b.get("vsync_ms") or 0.0)
                        own = (1 + int(b.get("missed", 0))) * vsync if vsync > 0 else float("nan")
                        self.frames.append((time.monotonic(), int(b["frame"]), own))
                        self.stats.append(tuple(b.get(k) for k in FRAME_FIELDS))
        finally:
            sock.close(0)


class ApiLoad(threading.Thread):
    """One API client sending valid requests and malformed bytes until halted; counts the outcomes."""

    def __init__(self, info, seed: int, timeout: float):
        super().__init__(daemon=True)
        self.info, self.rng, self.timeout = info, random.Random(seed), timeout
        self.halt = threading.Event()
        self.sent: Counter = Counter()
        self.errors: Counter = Counter()  # error replies: answers
        self.unanswered: list[str] = []

    def run(self) -> None:
        from services.launcher.client import ApiError, Client

        c = Client(self.info, timeout=self.timeout)
        ops = {
            "status": lambda: c.status(),
            "stats_past": lambda: c.stats(30, past=True),
            "config_set": lambda: c.config_set("point_size_max_px", self.rng.choice((12.0, 12.5))),
            "measure_list": lambda: c.measurements(),
            "malformed": lambda: c.raw(self.rng.choice(MALFORMED)),
        }
        names = list(ops)
        try:
            while not self.halt.is_set():
                name = self.rng.choice(names)
                self.sent[name] += 1
                try:
                    reply = ops[name]()
                    if name == "malformed" and (reply.get("error") or reply.get("status") == "error"):
                        self.errors[name] += 1
                except ApiError as exc:
                    if str(exc).startswith("no reply"):
                        self.unanswered.append(f"{name}: {exc}")
                        c.close()
                        c = Client(self.info, timeout=self.timeout)  # a late reply must not answer the next
                    else:
                        self.errors[name] += 1
                self.halt.wait(self.rng.uniform(0.02, 0.2))
        finally:
            c.close()


def _rss_mb(pid: int) -> float:
    import psutil

    try:
        return psutil.Process(pid).memory_info().rss / 2**20
    except psutil.Error:
        return float("nan")


def _all_ready(client, timeout: float) -> dict:
    deadline = time.monotonic() + timeout
    while True:
        services = client.status().services
        if all(services[s].get("ready") and services[s].get("alive") for s in SERVICES):
            return services
        if time.monotonic() > deadline:
            raise RuntimeError(f"services not ready again within {timeout:.0f} s: {services}")
        time.sleep(0.1)


def frame_gaps(frames: list[tuple]) -> tuple[np.ndarray, np.ndarray, float]:
    """Arrival times, each gap between consecutive frames in frames (1: no frame missed), and the
    median frame in seconds. A gap is render's own interval (a frame's third element, ms) where the
    frames carry one, else the arrival interval, in median intervals; or the missing frame
    numbers, whichever is larger."""
    t = np.array([f[0] for f in frames], dtype=np.float64)
    n = np.array([f[1] for f in frames])
    own = np.array([f[2] if len(f) > 2 else np.nan for f in frames], dtype=np.float64)[1:] / 1e3
    interval = np.diff(t)
    if np.isfinite(own).any():
        interval = np.where(np.isfinite(own), own, interval)
    median = float(np.median(interval))
    steps = np.diff(n).astype(np.float64)
    return t, np.maximum(interval / median, np.where(steps > 0, steps, 0.0)), median


def as_received(frames: list[tuple]) -> list[tuple[float, int]]:
    """The frames without render's own intervals: the gaps as this process received them."""
    return [(f[0], f[1]) for f in frames]


def _render_touched(t: np.ndarray, f: Fault, end: float, render_t: list[float]) -> bool:
    """Whether a fault of render lies within ``f``'s window (from a little before it) or within
    the window's last gap: a gap that begins inside the window and ends after render was stopped
    is render's stall, not ``f``'s (a soak counted a 2.3 s SIGSTOP of render 0.01 s after a lod
    kill's window as that kill's stall of 101 frames)."""
    i = int(np.searchsorted(t, end, side="right"))  # arrivals are in order: the first one after the window
    last = float(t[i]) if i < len(t) else end
    return any(f.t - STALL_WINDOW_S - 3 <= r <= last for r in render_t)


def fault_stalls(
    frames: list[tuple], faults: list[Fault], stats: list[tuple] | None = None, cpu: dict | None = None
) -> dict:
    """Per fault window of a service other than render (as in :func:`stall_figures`), its longest
    gap and lost frames against the fault-free windows of as many gaps (module doc). With
    ``stats`` (a :data:`FRAME_FIELDS` tuple per frame), each row also says when in the window the
    longest gap ended, what the frame that ended it and the one before it took, the other
    faults within the window and the window before it (what else was restarting), and, with
    ``cpu`` (a :class:`~bench.cpu_share.CpuSampler`'s series), where the machine's CPU went then."""
    empty = {"per_fault": [], "excess_stall_frames": None, "median_excess_frames": None}
    empty.update(excess_lost_frames=None, beyond_quiet_p95=0, quiet_gaps=0, quiet_p50_frames=None)
    empty.update(
        longest_by_kind={k: None for k in KINDS},
        unstolen_stall_frames=None,
        unstolen_worst_fault=None,
        quiet_unstolen_longest=None,
        stolen_gaps=None,
    )
    if len(frames) < 3:
        return empty
    t, size, median = frame_gaps(frames)
    disturbed = np.zeros(len(size), bool)
    for f in faults:
        disturbed |= (t[1:] >= f.t) & (t[:-1] <= f.t + f.held_s + STALL_WINDOW_S)
    quiet = size[~disturbed]
    # what the hypervisor took during each gap: a gap in which it took a frame's time of a core
    # or more is the host's as much as the fault's
    stolen = cpu_share.stolen_ms(cpu, t[:-1], t[1:]) if cpu is not None else None
    unstolen = stolen < median * 1e3 if cpu is not None else None
    render_t = [f.t for f in faults if f.service == "render"]
    rows = []
    for f in faults:
        end = f.t + f.held_s + STALL_WINDOW_S
        if f.service == "render" or _render_touched(t, f, end, render_t):
            continue
        inside = np.flatnonzero((t[1:] >= f.t) & (t[:-1] <= end))
        mine = size[inside]
        m = len(mine)
        if m == 0 or len(quiet) < m:
            continue
        runs = np.lib.stride_tricks.sliding_window_view(quiet, m)
        longest_q = runs.max(axis=1)
        lost_q = (runs - 1.0).sum(axis=1)
        p50, p95 = float(np.median(longest_q)), float(np.percentile(longest_q, 95))
        rows.append(
            {
                "fault": f"{f.kind} {f.service}",
                "gaps": m,
                "longest": round(float(mine.max()), 1),
                "quiet_p50": round(p50, 1),
                "quiet_p95": round(p95, 1),
                "excess": round(float(mine.max()) - p50, 1),
                "lost_excess": round(float((mine - 1.0).sum() - np.median(lost_q)), 1),
            }
        )
        if stats is not None:
            k = int(inside[np.argmax(mine)])
            rows[-1]["at_s"] = round(float(t[k + 1] - f.t), 2)
            rows[-1]["frame"] = dict(zip(FRAME_FIELDS, stats[k + 1]))
            rows[-1]["frame_before"] = dict(zip(FRAME_FIELDS, stats[k]))
            rows[-1]["other_faults"] = [
                f"{o.kind} {o.service} at {o.t - f.t:+.1f} s"
                for o in faults
                if o is not f and f.t - STALL_WINDOW_S <= o.t <= end
            ]
            if cpu is not None:
                rows[-1]["cpu"] = cpu_share.around(cpu, [t[k + 1]], before=float(size[k]) * median)
                rows[-1]["stolen_ms"] = round(float(stolen[k]), 1)
                clean = mine[unstolen[inside]]
                rows[-1]["longest_unstolen"] = round(float(clean.max()), 1) if len(clean) else None
    if not rows:
        return {**empty, "quiet_gaps": int(len(quiet))}
    excess = [r["excess"] for r in rows]
    unstolen_rows = [r for r in rows if r.get("longest_unstolen") is not None]
    worst_unstolen = max(unstolen_rows, key=lambda r: r["longest_unstolen"], default=None)
    quiet_unstolen = quiet[unstolen[~disturbed]] if unstolen is not None else np.empty(0)
    by_kind = {k: [r["longest"] for r in rows if r["fault"].startswith(k + " ")] for k in KINDS}
    return {
        "longest_by_kind": {k: max(v) if v else None for k, v in by_kind.items()},
        "unstolen_stall_frames": worst_unstolen["longest_unstolen"] if worst_unstolen else None,
        "unstolen_worst_fault": worst_unstolen["fault"] if worst_unstolen else None,
        "quiet_unstolen_longest": round(float(quiet_unstolen.max()), 1) if len(quiet_unstolen) else None,
        "stolen_gaps": int((~unstolen).sum()) if unstolen is not None else None,
        "per_fault": rows,
        "excess_stall_frames": max(excess),
        "median_excess_frames": round(float(np.median(excess)), 1),
        "excess_lost_frames": max(r["lost_excess"] for r in rows),
        "beyond_quiet_p95": sum(r["longest"] > r["quiet_p95"] for r in rows),
        "quiet_gaps": int(len(quiet)),
        "quiet_p50_frames": round(float(np.median([r["quiet_p50"] for r in rows])), 1),
    }


def stall_figures(frames: list[tuple], faults: list[Fault]) -> dict:
    """The longest gap between consecutive frames within ``STALL_WINDOW_S`` after a fault of a
    service other than render (windows that a render fault touches are left out), in frames as
    :func:`frame_gaps` counts them, and the longest far from every fault."""
    if len(frames) < 3:
        return {
            "median_frame_ms": None,
            "longest_stall_frames": None,
            "quiet_longest_gap_frames": None,
            "worst_fault": None,
            "windows": 0,
        }
    t, size, median = frame_gaps(frames)
    render_t = [f.t for f in faults if f.service == "render"]
    worst, worst_fault, windows = 1.0, None, 0
    near = np.zeros(len(size), bool)  # gaps within a second before a fault to its window's end
    for f in faults:
        end = f.t + f.held_s + STALL_WINDOW_S
        near |= (t[1:] >= f.t - 1.0) & (t[:-1] <= end)
        if f.service == "render" or _render_touched(t, f, end, render_t):
            continue
        windows += 1
        inside = size[(t[1:] >= f.t) & (t[:-1] <= end)]
        if len(inside) and inside.max() > worst:
            worst, worst_fault = float(inside.max()), f"{f.kind} {f.service}"
    quiet = size[~near]
    return {
        "median_frame_ms": median * 1e3,
        "longest_stall_frames": round(worst, 1),
        "quiet_longest_gap_frames": round(max(1.0, float(quiet.max()) if len(quiet) else 1.0), 1),
        "worst_fault": worst_fault,
        "windows": windows,
    }


@dataclass
class SoakPlan:
    seconds: float
    every: float = 6.0
    seed: int = 11
    scale: float = 0.15
    services: tuple = SERVICES
    kinds: tuple = KINDS
    max_faults: int | None = None
    first_after: float = 2.0  # seconds of undisturbed frames before the first fault
    # after lod's first selection, before the soak: its first lists draw the configured budget
    # (all 110,000 points of the sample, 120-180 ms frames) until the dynamic budget comes down
    settle_s: float = 3.0
    extra_args: list = field(default_factory=list)


def soak(plan: SoakPlan) -> dict:
    """One soak run; returns the report (a dict of plain values)."""
    from bench.live_run import run_base, start_run, wait_for_run
    from protocol.shm import segments
    from services.launcher.client import Client
    from services.launcher.scene import ensure_dataset
    from services.launcher.supervisor import stop_launcher

    rng = random.Random(plan.seed)
    dataset = ensure_dataset(str(ROOT / "data" / "autzen_trim.laz"))
    base = run_base()
    launcher = start_run([dataset], ["--scale", str(plan.scale), "--path", "orbit", *plan.extra_args], base)
    probe, loads, faults = None, [], []
    sampler = cpu_share.CpuSampler(launcher.pid)
    sampler.start()
    report: dict = {"dataset": dataset, "seconds": plan.seconds, "seed": plan.seed, "run_args": plan.extra_args}
    try:
        deadline = time.monotonic() + 90
        info = wait_for_run(launcher, base)
        if info is None:
            raise RuntimeError("the run did not start")
        report["run_id"], prefix = info.run_id, info.shm_prefix
        c = Client(info, timeout=30)
        while c.status().frames < 5:
            if time.monotonic() > deadline + 60:
                raise RuntimeError("no frames from render")
            time.sleep(0.2)
        # a lod killed while its kernels compile (a fresh checkout: numba's cache is empty) never
        # writes the cache and compiles again after each kill: the whole soak would draw nothing
        while not c.status().services["lod"]["counters"].get("selections"):
            if time.monotonic() > deadline + 240:
                raise RuntimeError("lod made no selection (its kernels did not compile in time)")
            time.sleep(0.5)
        time.sleep(plan.settle_s)
        services = _all_ready(c, 60)
        render_pid0 = services["render"]["pid"]
        rss0 = {"launcher": _rss_mb(launcher.pid), "render": _rss_mb(render_pid0)}
        probe = FrameProbe(info.addresses["render_pub"])
        probe.start()
        loads = [ApiLoad(info, plan.seed * 100 + i, timeout=30) for i in range(3)]
        for t in loads:
            t.start()
        t_start = time.monotonic()
        t_end = t_start + plan.seconds
        next_fault = t_start + plan.first_after
        render_rss: dict[int, list[float]] = {}  # per render process: RSS when first and last sampled
        next_sample = 0.0
        while time.monotonic() < t_end:
            if time.monotonic() >= next_sample:
                rpid = int(services["render"]["pid"])
                render_rss.setdefault(rpid, [_rss_mb(rpid)] * 2)[1] = _rss_mb(rpid)
                next_sample = time.monotonic() + 2.0
            if time.monotonic() < next_fault or (plan.max_faults is not None and len(faults) >= plan.max_faults):
                time.sleep(min(0.1, max(0.0, t_end - time.monotonic())))
                continue
            name, kind = rng.choice(plan.services), rng.choice(plan.kinds)
            pid = int(services[name]["pid"])
            fault = Fault(time.monotonic(), name, kind, pid)
            if kind == "kill":
                os.kill(pid, signal.SIGKILL)
            else:
                os.kill(pid, signal.SIGSTOP)
                fault.held_s = rng.uniform(1.0, 3.0)
                time.sleep(fault.held_s)
                os.kill(pid, signal.SIGCONT)
            faults.append(fault)
            time.sleep(0.5)  # the launcher notices the death before "ready" is asked again
            services = _all_ready(c, 60)
            next_fault = time.monotonic() + rng.expovariate(1.0 / plan.every)
        report["soaked_s"] = time.monotonic() - t_start
        for t in loads:
            t.halt.set()
        for t in loads:
            t.join(timeout=40)
        services = _all_ready(c, 60)
        report["restarts"] = {s: int(services[s]["restarts"]) for s in SERVICES}
        rss1 = {"launcher": _rss_mb(launcher.pid), "render": _rss_mb(int(services["render"]["pid"]))}
        report["rss_mb"] = {k: {"start": rss0[k], "end": rss1[k]} for k in rss0}
        last = render_rss.get(int(services["render"]["pid"]), [rss1["render"]])
        report["rss_mb"]["render_last_process"] = {"start": last[0], "end": rss1["render"]}
        report["render_replaced"] = int(services["render"]["pid"]) != render_pid0
        probe.halt.set()
        probe.join(timeout=5)
        c.shutdown()
        c.close()
        launcher.wait(timeout=30)
        report["launcher_exit"] = launcher.returncode
        report["segments_left"] = segments(prefix)
    finally:
        for t in loads:
            t.halt.set()
        if probe is not None:
            probe.halt.set()
        sampler.halt.set()
        stop_launcher(launcher)
    report["faults"] = [
        {"t": round(f.t - t_start, 2), "service": f.service, "kind": f.kind, "pid": f.pid, "held_s": round(f.held_s, 2)}
        for f in faults
    ]
    report["faults_by"] = {
        s: {k: sum(1 for f in faults if (f.service, f.kind) == (s, k)) for k in KINDS} for s in SERVICES
    }
    report["frames"] = len(probe.frames)
    # the wall-clock time of t = 0 of the frame series and the faults: to place them in the run's log
    report["start_wall_s"] = time.time() - (time.monotonic() - t_start)
    report["frame_series"] = {
        "t": [round(f[0] - t_start, 4) for f in probe.frames],
        "frame": [f[1] for f in probe.frames],
        "own_ms": [f[2] for f in probe.frames],
        **{k: [row[i] for row in probe.stats] for i, k in enumerate(FRAME_FIELDS)},
    }
    report["stall"] = stall_figures(probe.frames, faults)
    report["stall_as_received"] = stall_figures(as_received(probe.frames), faults)
    report["fault_stall"] = fault_stalls(probe.frames, faults, probe.stats, sampler.series)
    soaked = [i for i, x in enumerate(sampler.series["t"]) if t_start <= x <= t_start + report["soaked_s"]]
    during = {k: [v[i] for i in soaked] for k, v in sampler.relative(t_start).items()}
    missed = FRAME_FIELDS.index("missed")
    slow = [f[0] for f, st in zip(probe.frames, probe.stats) if 1 + int(st[missed] or 0) >= SLOW_FRAME_VSYNCS]
    report["cpu"] = {
        "summary": cpu_share.summary(during),
        "around_slow_frames": cpu_share.around(sampler.series, slow),
        "slow_frames": len(slow),
        "period_s": sampler.period,
        "series": during,
    }
    sent, errors = Counter(), Counter()
    for t in loads:
        sent.update(t.sent)
        errors.update(t.errors)
    report["requests"] = {"sent": dict(sent), "error_replies": dict(errors)}
    report["unanswered"] = [u for t in loads for u in t.unanswered]
    return report


def print_report(r: dict) -> None:
    print(f"\nsoak of {r['soaked_s']:.0f} s on {Path(r['dataset']).name}, seed {r['seed']}, run {r['run_id']}")
    print(f"\n{'service':12s} {'SIGKILL':>8s} {'SIGSTOP':>8s} {'restarts':>9s}")
    for s in SERVICES:
        fb = r["faults_by"][s]
        print(f"{s:12s} {fb['kill']:>8d} {fb['stop']:>8d} {r['restarts'][s]:>9d}")
    print(f"\n{'request':14s} {'sent':>6s} {'error replies':>14s}")
    for k, v in sorted(r["requests"]["sent"].items()):
        print(f"{k:14s} {v:>6d} {r['requests']['error_replies'].get(k, 0):>14d}")
    print(f"\n{'RSS MB':20s} {'start':>8s} {'end':>8s}")
    for k, v in r["rss_mb"].items():
        print(f"{k:20s} {v['start']:>8.1f} {v['end']:>8.1f}")
    st = r["stall"]
    print("\n== headline ==")
    print(
        f"faults injected: {len(r['faults'])} ({sum(f['kind'] == 'kill' for f in r['faults'])} SIGKILL, "
        f"{sum(f['kind'] == 'stop' for f in r['faults'])} SIGSTOP); restarts: {sum(r['restarts'].values())}"
    )
    print(
        f"longest render stall after a fault of another service: {st['longest_stall_frames']} frames "
        f"(median frame {st['median_frame_ms'] or 0:.1f} ms, {st['windows']} fault windows, worst: {st['worst_fault']}); "
        f"baseline, far from every fault: {st['quiet_longest_gap_frames']} frames (render's own vsync count)"
    )
    received = r["stall_as_received"]
    print(
        f"  as this process received the frames: {received['longest_stall_frames']} frames after a fault "
        f"(worst: {received['worst_fault']}), {received['quiet_longest_gap_frames']} far from every fault"
    )
    fs = r["fault_stall"]
    if fs["per_fault"]:
        print(
            f"stall the faults caused (a fault window's longest gap minus the median longest gap of fault-free "
            f"windows of as many frames, typically {fs['quiet_p50_frames']}): worst {fs['excess_stall_frames']} "
            f"frames, median {fs['median_excess_frames']}; frames lost beyond noise, worst window: "
            f"{fs['excess_lost_frames']}; fault windows beyond the fault-free 95th percentile: "
            f"{fs['beyond_quiet_p95']} of {len(fs['per_fault'])} (chance: 5 %)"
        )
        kinds = fs["longest_by_kind"]
        print(
            f"  by kind: after a SIGKILL (the service died) {kinds['kill']} frames at the longest, "
            f"after a SIGSTOP (it froze 1-3 s) {kinds['stop']}"
        )
        if fs.get("unstolen_stall_frames") is not None:
            print(
                f"  leaving out the {fs['stolen_gaps']} gaps in which the hypervisor took a frame's time of a core "
                f"or more: worst {fs['unstolen_stall_frames']} frames after a fault ({fs['unstolen_worst_fault']}), "
                f"{fs['quiet_unstolen_longest']} far from every fault"
            )
        for w in sorted(fs["per_fault"], key=lambda w: -w["longest"])[:3]:
            if "frame" in w:
                fr, bf = w["frame"], w["frame_before"]
                print(
                    f"  {w['fault']}: {w['longest']} frames at +{w['at_s']} s; the frame before the gap took "
                    f"{bf['wall_ms']:.0f} ms (draw {bf['draw_ms']:.0f}, drain {bf['drain_ms']:.1f}, upload "
                    f"{bf['upload_ms']:.1f}, {bf['uploads']} uploads, {bf['points']} points), the one after "
                    f"{fr['wall_ms']:.0f} ms ({fr['missed']} vsyncs missed before it); other faults: "
                    f"{', '.join(w['other_faults']) or 'none'}"
                    + (
                        f"; CPU then: the run {100 * w['cpu']['run']:.0f} %, other processes "
                        f"{100 * w['cpu']['outside']:.0f} %, the hypervisor took {w['stolen_ms']:.0f} core-ms "
                        "during the gap"
                        if w.get("cpu") and w["cpu"]["busy"] is not None
                        else ""
                    )
                )
    else:
        print(f"stall the faults caused: no fault window to compare ({fs['quiet_gaps']} fault-free gaps)")
    cpu = r.get("cpu")
    if cpu and cpu["summary"]["busy"]:
        sm, sl = cpu["summary"], cpu["around_slow_frames"]
        print(
            f"CPU, share of the machine's cores (mean / p95 of {cpu.get('period_s', 0.1):g} s samples): the run "
            + " / ".join(f"{100 * sm['run'][q]:.0f}" for q in ("mean", "p95"))
            + " %, this bench "
            + " / ".join(f"{100 * sm['bench'][q]:.0f}" for q in ("mean", "p95"))
            + " %, other processes "
            + " / ".join(f"{100 * sm['outside'][q]:.0f}" for q in ("mean", "p95"))
            + " %, the hypervisor (steal) "
            + " / ".join(f"{100 * sm['steal'][q]:.1f}" for q in ("mean", "p95"))
            + " %"
        )
        if sl["busy"] is not None:
            print(
                f"  around the {cpu['slow_frames']} frames of >= {SLOW_FRAME_VSYNCS} vsyncs: the run "
                f"{100 * sl['run']:.0f} %, this bench {100 * sl['bench']:.0f} %, other processes "
                f"{100 * sl['outside']:.0f} %, steal {100 * sl['steal']:.1f} %"
            )
    print(f"shared-memory segments left: {len(r['segments_left'])}; launcher exit {r['launcher_exit']}")
    print(f"requests: {sum(r['requests']['sent'].values())} sent, unanswered {len(r['unanswered'])}")
    for u in r["unanswered"][:5]:
        print(f"  unanswered: {u}")
    rs = r["rss_mb"]
    print(
        f"RSS launcher {rs['launcher']['start']:.0f} -> {rs['launcher']['end']:.0f} MB, render "
        f"{rs['render']['start']:.0f} -> {rs['render']['end']:.0f} MB"
        + (
            f" (render was restarted: a new process at the end, {rs['render_last_process']['start']:.0f} -> "
            f"{rs['render_last_process']['end']:.0f} MB over its own life)"
            if r["render_replaced"]
            else ""
        )
    )


def main(args: argparse.Namespace) -> int:
    plan = SoakPlan(
        seconds=args.minutes * 60,
        every=args.every,
        seed=args.seed,
        scale=args.scale,
        services=tuple(args.services),
        kinds=tuple(args.kinds),
        extra_args=render_niceness_options(args.render_niceness),
    )
    report = soak(plan)
    print_report(report)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(report, indent=2))
    print(f"results: {args.out}")
    return 0
