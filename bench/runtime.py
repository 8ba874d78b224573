"""`pcvr bench runtime`: what the runtime itself costs, measured on a real run.

Starts a whole run (launcher, loader, lod, render, interaction; simulated Vive) on the bundled
samples plus, by default, a synthetic 3M-point urban cloud so the loader has real work, subscribes
to render's ``frame_stats`` like any tool can, and measures in three phases:

1. **steady** -- static overview pose, everything loaded: the render process's CPU time per frame
   (main thread, and the whole process incl. llvmpipe's threads via psutil), split into socket
   drain, upload, draw and submit, plus the runtime's own overhead outside the pipeline;
2. **loading** -- the colour scheme switched every ``--switch`` seconds, so every node is read,
   converted and uploaded again (the loader is busy): the same figures for frames inside a load
   wave (the render loop must not block: p99 of its CPU time), node request -> on-GPU latency,
   wave duration, loader throughput into shared memory (MB/s);
3. **orbit** -- the orbit head path: pose publish -> answering draw list latency.

Dynamic budget off and a fixed ``--budget`` keep the phases comparable. Prints tables and the
headline figures at the end; writes JSON to ``--out``.
"""

from __future__ import annotations

import argparse
import json
import logging
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from bench.live_run import add_render_niceness, render_niceness_options
from services.launcher.stats import describe  # one percentile summary for the API and the benchmarks
from services.launcher.supervisor import stop_launcher

log = logging.getLogger("bench")

ROOT = Path(__file__).resolve().parents[1]
SCHEMES = ("intensity", "classification", "elevation", "rgb")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "datasets", nargs="*", help="datasets or point files (default: data/vol_total.laz, data/autzen_trim.laz)"
    )
    p.add_argument("--synth", default="3M", help="also a synthetic urban cloud of this many points (0 = none)")
    p.add_argument("--scale", type=float, default=0.15, help="fraction of the Vive's 1080x1200 per eye")
    p.add_argument("--seconds", type=float, default=8.0, help="length of the steady and orbit phases")
    p.add_argument("--waves", type=int, default=8, help="colour-scheme switches in the loading phase")
    p.add_argument("--switch", type=float, default=1.5, help="seconds between colour-scheme switches")
    p.add_argument("--budget", type=int, default=60_000, help="points per frame (dynamic budget off)")
    p.add_argument(
        "--memory",
        default="4M",
        help="shared-memory pool budget (small, so a colour switch must read nodes again, not re-announce cached ones)",
    )
    p.add_argument(
        "--pipeline",
        choices=("auto", "simple"),
        default="auto",
        help="render with the multi-pass pipeline, or the runtime's minimal pass (llvmpipe: isolates the runtime)",
    )
    add_render_niceness(p, "what render's priority costs the loader")
    p.add_argument("--out", default=str(ROOT / "bench" / "out" / "runtime.json"), help="JSON results file")


class Probe:
    """Collects every frame_stats of the run (arrival time, body) and samples render's process CPU."""

    def __init__(self, info):
        import psutil
        import zmq

        from protocol import messages as M

        self.M = M
        self.sock = zmq.Context.instance().socket(zmq.SUB)
        self.sock.setsockopt(zmq.RCVHWM, 100000)
        self.sock.setsockopt(zmq.SUBSCRIBE, M.FrameStats.TYPE.encode())
        self.sock.connect(info.addresses["render_pub"])
        self.proc = psutil.Process(info.pids["render"])
        self.frames: list[tuple[float, dict, float]] = []  # (arrival, body, render process cpu s)

    def pump(self, seconds: float) -> None:
        from services.runtime.transport import receive

        end = time.monotonic() + seconds
        while True:
            left = end - time.monotonic()
            if left <= 0:
                break
            if self.sock.poll(min(left, 0.05) * 1000):
                cpu = sum(self.proc.cpu_times()[:2])
                for env, _ in receive(self.sock, log):
                    self.frames.append((time.monotonic(), env.body, cpu))

    def since(self, t0: float, t1: float | None = None):
        return [f for f in self.frames if f[0] >= t0 and (t1 is None or f[0] <= t1)]


def frame_table(frames, title: str, contiguous: bool = True) -> dict:
    bodies = [b for _, b, _ in frames]
    out = {"frames": len(bodies)}
    for k in ("cpu_ms", "overhead_ms", "drain_ms", "upload_ms", "draw_ms", "submit_ms", "wall_ms", "gpu_ms"):
        out[k] = describe(b.get(k) for b in bodies)
    if len(frames) > 2:
        span = frames[-1][1]["frame"] - frames[0][1]["frame"]
        if contiguous:  # the loading phase's frames come from several waves: no rate across the gaps
            out["process_cpu_ms_per_frame"] = (frames[-1][2] - frames[0][2]) * 1e3 / max(span, 1)
            out["fps"] = (len(frames) - 1) / (frames[-1][0] - frames[0][0])
        else:
            pairs = [
                (b[2] - a[2], b[1]["frame"] - a[1]["frame"])
                for a, b in zip(frames, frames[1:])
                if 0 < b[1]["frame"] - a[1]["frame"] <= 3
            ]  # within a wave
            span = sum(p[1] for p in pairs)
            out["process_cpu_ms_per_frame"] = sum(p[0] for p in pairs) * 1e3 / span if span else 0.0
    out["points"] = float(np.mean([b["points"] for b in bodies])) if bodies else 0.0
    out["uploads"] = int(sum(b["uploads"] for b in bodies))
    rate = f"{out['fps']:.1f} fps, " if "fps" in out else ""
    print(
        f"\n{title}: {out['frames']} frames, {rate}{out['points']:.0f} points/eye, "
        f"render process CPU {out.get('process_cpu_ms_per_frame', 0):.1f} ms/frame (all threads)"
    )
    print(f"  {'':14s} {'mean':>8s} {'p50':>8s} {'p95':>8s} {'p99':>8s} {'max':>8s}")
    for k in ("cpu_ms", "overhead_ms", "drain_ms", "upload_ms", "draw_ms", "submit_ms", "wall_ms"):
        d = out[k]
        if d.get("n"):
            print(f"  {k:14s} " + " ".join(f"{d[s]:8.2f}" for s in ("mean", "p50", "p95", "p99", "max")))
    return out


def main(args: argparse.Namespace) -> int:
    from bench.live_run import run_base, start_run, wait_for_run
    from services.launcher.client import Client
    from services.launcher.scene import ensure_dataset

    sources = args.datasets or [str(ROOT / "data" / "vol_total.laz"), str(ROOT / "data" / "autzen_trim.laz")]
    datasets = [ensure_dataset(s) for s in sources]
    if args.synth and str(args.synth) != "0":
        from services.launcher.scene import cache_dir

        laz = cache_dir() / f"synth-{args.synth}.laz"
        if not laz.exists():
            subprocess.run(
                [sys.executable, "-m", "services.launcher.cli", "synth", "-n", str(args.synth), "-q", str(laz)],
                check=True,
                cwd=ROOT,
            )
        datasets.append(ensure_dataset(str(laz)))
    base = run_base()
    options = ["--scale", str(args.scale), "--memory", args.memory, "--pipeline", args.pipeline]
    options += ["--set", "dynamic_budget=off", "--set", f"budget={args.budget}"]
    options += render_niceness_options(args.render_niceness)
    launcher = start_run(datasets, options, base)
    results: dict = {"datasets": datasets, "scale": args.scale, "budget": args.budget, "pipeline": args.pipeline}
    results["render_niceness"] = args.render_niceness
    try:
        deadline = time.monotonic() + 90
        info = wait_for_run(launcher, base)
        if info is None:
            print("bench runtime: the run did not start", file=sys.stderr)
            return 1
        c = Client(info, timeout=60)
        probe = Probe(info)
        while c.status().frames < 5 and time.monotonic() < deadline + 60:
            time.sleep(0.2)
        st = c.status()
        print(
            f"run {info.run_id}: {len(datasets)} clouds, pool {st.pool['slots']} slots x "
            f"{st.pool['slot_bytes'] // 1024} KiB, scale {args.scale}, budget {args.budget} points"
        )
        c.path_play("overview")
        # let everything load: no uploads for 2 s
        quiet_since = time.monotonic()
        t_end = time.monotonic() + 90
        while time.monotonic() < t_end and time.monotonic() - quiet_since < 2.0:
            n0 = len(probe.frames)
            probe.pump(0.25)
            if any(b["uploads"] for _, b, _ in probe.frames[n0:]) or len(probe.frames) == n0:
                quiet_since = time.monotonic()
        t0 = time.monotonic()
        probe.pump(args.seconds)
        results["steady"] = frame_table(probe.since(t0), "steady (everything resident, static pose)")

        # warm-up: one switch to every scheme, so the pipeline's shader variants are compiled (and
        # cached) before the measured waves: a compile is a one-off cost, not the loader's
        for scheme in SCHEMES:
            c.config_set("color_scheme", scheme)
            probe.pump(args.switch)
        # loading waves: each colour switch makes every selected node load again
        loader0 = c.status().services["loader"]["counters"]
        waves = []
        for i in range(args.waves):
            scheme = SCHEMES[i % len(SCHEMES)]
            t_switch = time.monotonic()
            c.config_set("color_scheme", scheme)
            probe.pump(args.switch)
            fr = probe.since(t_switch)
            up = [f for f in fr if f[1]["uploads"]]
            t_last = up[-1][0] if up else t_switch
            waves.append(
                {
                    "scheme": scheme,
                    "t0": t_switch,
                    "t1": t_last,
                    "seconds": t_last - t_switch,
                    "nodes": sum(f[1]["uploads"] for f in up),
                    "points": sum(f[1]["upload_points"] for f in up),
                    "load_ms": [x for f in up for x in f[1].get("load_ms", [])],
                }
            )
        loader1 = c.status().services["loader"]["counters"]
        busy = [f for w in waves for f in probe.since(w["t0"], w["t1"]) if w["t1"] > w["t0"]]
        results["loading"] = frame_table(
            busy, "loading (frames inside load waves: the loader is busy)", contiguous=False
        )
        mb = (loader1.get("bytes", 0) - loader0.get("bytes", 0)) / 2**20
        busy_s = loader1.get("busy_s", 0) - loader0.get("busy_s", 0)
        results["loader"] = {
            "waves": [{k: v for k, v in w.items() if k not in ("t0", "t1", "load_ms")} for w in waves],
            "mb_written": mb,
            "mb_per_s_busy": mb / busy_s if busy_s else 0.0,
            "mb_per_s_wall": mb / sum(w["seconds"] for w in waves) if waves else 0.0,
            "nodes_read": loader1.get("nodes", 0) - loader0.get("nodes", 0),
            "cache_hits": loader1.get("reannounced", 0) - loader0.get("reannounced", 0),
            "request_to_gpu_ms": describe(x for w in waves for x in w["load_ms"]),
            "wave_s": describe(w["seconds"] for w in waves),
        }
        L = results["loader"]
        print(
            f"\nloader: {L['nodes_read']} nodes read ({L['cache_hits']} re-announced from cached slots), {mb:.0f} MB into shared memory at {L['mb_per_s_busy']:.0f} MB/s "
            f"(while reading; {L['mb_per_s_wall']:.0f} MB/s over the waves' wall time); wave p50 "
            f"{L['wave_s'].get('p50', 0):.2f} s"
        )
        d = L["request_to_gpu_ms"]
        if d.get("n"):
            print(
                f"node request -> on GPU: p50 {d['p50']:.0f} ms, p95 {d['p95']:.0f} ms, max {d['max']:.0f} ms ({d['n']} nodes)"
            )

        c.config_set("color_scheme", "rgb")
        c.path_play("orbit")
        probe.pump(2.0)
        t0 = time.monotonic()
        probe.pump(args.seconds)
        orbit = probe.since(t0)
        results["orbit"] = frame_table(orbit, "orbit (head moving, selection changing)")
        lat = describe(b.get("pose_to_draw_ms", -1) for _, b, _ in orbit)
        ans = describe(b.get("lod_answer_ms", -1) for _, b, _ in orbit)
        results["pose_to_draw_ms"], results["lod_answer_ms"] = lat, ans
        if lat.get("n"):
            print(
                f"pose publish -> lod sends the answering draw list: p50 {ans.get('p50', 0):.1f} ms, p95 "
                f"{ans.get('p95', 0):.1f} ms, p99 {ans.get('p99', 0):.1f} ms"
            )
            print(
                f"pose publish -> that draw list drained by render (next frame): p50 {lat['p50']:.1f} ms, "
                f"p95 {lat['p95']:.1f} ms, p99 {lat['p99']:.1f} ms"
            )
        c.shutdown()
        launcher.wait(timeout=30)
    finally:
        stop_launcher(launcher)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(results, indent=2))
    s, ld = results["steady"], results["loading"]
    print("\n== headline ==")
    print(
        f"render main-thread CPU per frame: steady p50 {s['cpu_ms'].get('p50', 0):.2f} / p99 {s['cpu_ms'].get('p99', 0):.2f} ms; "
        f"while loading p50 {ld['cpu_ms'].get('p50', 0):.2f} / p99 {ld['cpu_ms'].get('p99', 0):.2f} ms"
    )
    print(
        f"runtime overhead (outside the pipeline): steady p99 {s['overhead_ms'].get('p99', 0):.2f} ms, "
        f"loading p99 {ld['overhead_ms'].get('p99', 0):.2f} ms; upload p99 while loading {ld['upload_ms'].get('p99', 0):.2f} ms"
    )
    print(
        f"pose -> draw list sent p50 {results['lod_answer_ms'].get('p50', 0):.1f} ms, drained by render p50 "
        f"{results['pose_to_draw_ms'].get('p50', 0):.1f} ms; node request -> GPU p50 "
        f"{results['loader']['request_to_gpu_ms'].get('p50', 0):.0f} ms; loader {results['loader']['mb_per_s_busy']:.0f} MB/s"
    )
    print(f"results: {args.out}")
    return 0
