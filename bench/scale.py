"""`pcvr bench scale`: build and view a synthetic town of 1e7, 1e8 and 1e9 points in one run.

For each size: ``pcvr build synth:town?points=N&seed=S --memory-limit 680M`` in a child process of
its own (the input is streamed, :mod:`services.loader.synth_source`: a 1e9-point LAS file would
not fit this disk beside its dataset), measuring wall time, points/s, peak RSS and bytes per
point on disk; then a whole `pcvr run` (bench/live_run.py) on the dataset at one fixed budget
(dynamic budget off), flying the same scripted head path -- the built-in flyover then one orbit,
both derived from the scene's box, so scaled to its extent -- measuring lod's selection time
(sampled from its heartbeat), render's CPU time per frame (main thread, and the whole process
with llvmpipe's threads) and node load latency (first request -> on the GPU, from every
frame_stats). The dataset is deleted before the next size unless ``--keep`` (disk).

Headline: each size's build rate against the smallest size's, 1e9 against the 10-minute and
memory-limit goals, and the viewing figures of the largest size against the smallest's (goal:
within 1.3x).
"""

from __future__ import annotations

import argparse
import json
import logging
import shutil
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GOAL_BUILD_S = 600.0
GOAL_VIEW_RATIO = 1.3
log = logging.getLogger("bench")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--sizes", default="1e7,1e8,1e9", help="point counts of the synthetic town (1e7, 10M, ...)")
    p.add_argument("--memory-limit", default="680M", help="--memory-limit of every build")
    p.add_argument("--seed", type=int, default=1, help="seed of the synthetic town")
    p.add_argument(
        "--workdir",
        default=str(ROOT / "out" / "bench-scale"),
        help="where the datasets are built (a 1e9-point dataset takes ~40 GB)",
    )
    p.add_argument("--keep", action="store_true", help="keep every dataset (default: delete each after its size)")
    p.add_argument("--budget", type=int, default=100_000, help="points per frame, fixed (dynamic budget off)")
    p.add_argument("--scale", type=float, default=0.15, help="fraction of the Vive's 1080x1200 per eye")
    p.add_argument("--flyover-seconds", type=float, default=12.0, help="seconds of the flyover (12: its own speed)")
    p.add_argument(
        "--orbit-seconds", type=float, default=20.0, help="seconds of orbit after the flyover (20: one turn)"
    )
    p.add_argument("--no-view", action="store_true", help="build only")
    p.add_argument("--out", default=str(ROOT / "bench" / "out" / "scale.json"), help="JSON results file")
    p.add_argument("--plot", default=str(ROOT / "bench" / "plots" / "scale.png"), help="PNG plot")


def spec(n: int, seed: int) -> str:
    return f"synth:town?points={n}&seed={seed}"


def disk_bytes(path: Path) -> int:
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())


def build(n: int, seed: int, out: Path, limit: str) -> dict:
    from bench.build import build_in_child

    rec = build_in_child(spec(n, seed), out, limit)
    rec.update(n=n, rate=n / rec["wall"], disk=disk_bytes(out))
    rec["bytes_per_point"] = rec["disk"] / n
    return rec


def input_rate(n: int, seed: int, points: int = 4_000_000) -> float:
    """Points/s of the streamed input alone (its first ``points`` points, as pass 2 reads them):
    what generating the input costs, which a LAS file read from the page cache does not."""
    from services.loader.synth_source import SynthSource

    src = SynthSource(spec(n, seed))
    next(iter(src.chunks(16)))  # the kernel loaded
    m = min(n, points)
    t = time.perf_counter()
    got = 0
    for chunk in src.chunks(1 << 18):
        got += len(chunk)
        if got >= m:
            break
    return got / (time.perf_counter() - t)


def view(dataset: Path, args: argparse.Namespace) -> dict:
    """A whole run on ``dataset``: the flyover and an orbit at a fixed budget."""
    from bench.live_run import run_base, start_run, wait_for_run
    from bench.runtime import Probe
    from services.launcher.client import Client
    from services.launcher.stats import describe
    from services.launcher.supervisor import stop_launcher

    base = run_base()
    options = ["--scale", str(args.scale), "--path", "overview"]
    options += ["--set", "dynamic_budget=off", "--set", f"budget={args.budget}"]
    launcher = start_run([str(dataset)], options, base)
    try:
        info = wait_for_run(launcher, base)
        if info is None:
            raise RuntimeError(f"the run on {dataset} did not start")
        c = Client(info, timeout=60)
        probe = Probe(info)
        deadline = time.monotonic() + 300
        while True:  # lod answering (kernels loaded) and frames flowing
            st = c.status()
            lod_state = str(st.services.get("lod", {}).get("state", ""))
            if st.frames >= 5 and lod_state.startswith(("selecting", "waiting")):
                break
            if time.monotonic() > deadline:
                raise RuntimeError(f"the run on {dataset} is not drawing after 300 s (lod: {lod_state!r})")
            time.sleep(0.2)
        probe.pump(1.0)
        selections: list[float] = []
        seen = [-1]

        def fly(path: str, seconds: float, speed: float = 1.0) -> None:
            c.path_play(path, speed=speed)
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                probe.pump(min(0.25, max(end - time.monotonic(), 0.0)))
                counters = c.status().services.get("lod", {}).get("counters", {})
                if counters.get("selections", -1) != seen[0]:  # a selection since the last beat
                    seen[0] = counters.get("selections", -1)
                    selections.append(float(counters.get("select_ms", -1.0)))

        t0 = time.monotonic()
        fly("flyover", args.flyover_seconds, speed=12.0 / max(args.flyover_seconds, 1e-3))
        fly("orbit", args.orbit_seconds)
        frames = probe.since(t0)
        c.shutdown()
        launcher.wait(timeout=30)
    finally:
        stop_launcher(launcher)
    bodies = [b for _, b, _ in frames]
    span = bodies[-1]["frame"] - bodies[0]["frame"] if len(bodies) > 1 else 0
    return {
        "frames": len(bodies),
        "fps": (len(frames) - 1) / (frames[-1][0] - frames[0][0]) if len(frames) > 1 else 0.0,
        "points": sum(b["points"] for b in bodies) / max(len(bodies), 1),
        "select_ms": describe(selections),
        "lod_answer_ms": describe(b.get("lod_answer_ms", -1) for b in bodies),
        "render_cpu_ms": describe(b.get("cpu_ms") for b in bodies),
        "render_process_cpu_ms_per_frame": (frames[-1][2] - frames[0][2]) * 1e3 / span if span else 0.0,
        "load_ms": describe(x for b in bodies for x in b.get("load_ms", [])),
        "uploads": int(sum(b["uploads"] for b in bodies)),
    }


def _fmt_n(n: int) -> str:
    return f"{n:.0e}".replace("+0", "").replace("+", "")


def table(rows: list[dict]) -> None:
    print()
    print(
        f"{'points':>6} {'build s':>8} {'M pts/s':>8} {'input':>6} {'peak MB':>8} {'own MB':>7} {'B/pt':>6} {'nodes':>8} "
        f"{'select ms':>10} {'answer ms':>10} {'render ms':>10} {'proc ms':>8} {'load p50':>9} {'load p95':>9} {'fps':>5}"
    )
    for r in rows:
        v = r.get("view") or {}
        g = lambda k, s="p50", v=v: (v.get(k) or {}).get(s, float("nan"))  # noqa: E731
        print(
            f"{_fmt_n(r['n']):>6} {r['wall']:8.1f} {r['rate'] / 1e6:8.2f} {r.get('input_rate', 0) / 1e6:6.2f} "
            f"{r['peak_rss'] / 2**20:8.0f} "
            f"{r['peak_anon'] / 2**20:7.0f} {r['bytes_per_point']:6.1f} {r['nodes']:8,} "
            f"{g('select_ms'):10.2f} {g('lod_answer_ms'):10.2f} {g('render_cpu_ms'):10.2f} "
            f"{v.get('render_process_cpu_ms_per_frame', float('nan')):8.1f} {g('load_ms'):9.0f} "
            f"{g('load_ms', 'p95'):9.0f} {v.get('fps', float('nan')):5.1f}"
        )


VIEW_FIGURES = (
    ("LoD selection p50", "select_ms", "p50"),
    ("render CPU/frame p50", "render_cpu_ms", "p50"),
    ("node load p50", "load_ms", "p50"),
    ("node load p95", "load_ms", "p95"),
)


def headline(rows: list[dict], limit: str) -> list[str]:
    from services.runtime.sizes import parse_size

    lines = []
    first = rows[0]
    rates = ", ".join(f"{_fmt_n(r['n'])} {r['rate'] / 1e6:.2f} M/s ({r['rate'] / first['rate']:.2f}x)" for r in rows)
    lines.append(f"build rate against {_fmt_n(first['n'])}: {rates}")
    cap = parse_size(limit, "--memory-limit")
    for r in rows:
        goal = ""
        if r["n"] >= 10**9:
            goal = f" (goal: under {GOAL_BUILD_S / 60:.0f} min: {'met' if r['wall'] < GOAL_BUILD_S else 'MISSED'})"
        lines.append(
            f"{_fmt_n(r['n'])}: built in {r['wall']:.1f} s{goal}, peak RSS {r['peak_rss'] / 2**20:.0f} MB "
            f"(limit {cap / 2**20:.0f} MB: {'within' if r['peak_rss'] <= cap else 'OVER'}), "
            f"{r['bytes_per_point']:.1f} bytes/point on disk"
        )
    viewed = [r for r in rows if r.get("view")]
    if len(viewed) >= 2:
        a, b = viewed[0], viewed[-1]
        parts = []
        worst = 0.0
        for label, key, stat in VIEW_FIGURES:
            x, y = a["view"][key].get(stat), b["view"][key].get(stat)
            if x and y:
                worst = max(worst, y / x)
                parts.append(f"{label} {y / x:.2f}x ({x:.2f} -> {y:.2f} ms)")
        lines.append(f"viewing {_fmt_n(b['n'])} against {_fmt_n(a['n'])}: " + "; ".join(parts))
        lines.append(
            f"worst viewing ratio {worst:.2f}x (goal: within {GOAL_VIEW_RATIO}x: "
            f"{'met' if worst <= GOAL_VIEW_RATIO else 'MISSED'})"
        )
    return lines


def plot(rows: list[dict], path: str, limit_mb: float = 680.0) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8))
    n = [r["n"] for r in rows]
    a.plot(n, [r["rate"] / 1e6 for r in rows], "o-", label="build M points/s")
    a.set_xscale("log")
    a.set_xlabel("points")
    a.set_ylabel("M points/s (wall)")
    a2 = a.twinx()
    a2.plot(n, [r["peak_rss"] / 2**20 for r in rows], "s--", color="C1", label="peak RSS MB")
    a2.set_ylabel("peak RSS (MB)")
    a.set_ylim(0, max(r["rate"] for r in rows) / 1e6 * 1.3)
    a2.set_ylim(0, max(max(r["peak_rss"] for r in rows) / 2**20, limit_mb) * 1.3)
    a2.axhline(limit_mb, color="C1", lw=0.8, ls=":", label=f"limit {limit_mb:.0f} MB")
    a.legend(loc="lower left")
    a2.legend(loc="lower right")
    a.set_title("build (--memory-limit 680M)")
    viewed = [r for r in rows if r.get("view")]
    if viewed:
        for label, key, stat in VIEW_FIGURES:
            b.plot(
                [r["n"] for r in viewed], [r["view"][key].get(stat, float("nan")) for r in viewed], "o-", label=label
            )
        b.set_xscale("log")
        b.set_yscale("log")
        b.legend(fontsize=8)
    else:  # --no-view
        b.text(0.5, 0.5, "not viewed (--no-view)", ha="center", va="center", transform=b.transAxes)
    b.set_xlabel("points")
    b.set_ylabel("ms")
    b.set_title("viewing (fixed budget, same path)")
    fig.suptitle("pcvr bench scale: synthetic town")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    print(f"plot: {path}")


def main(args: argparse.Namespace) -> int:
    from services.runtime.errors import UserError
    from services.runtime.sizes import parse_count

    sizes = [parse_count(s) for s in args.sizes.split(",") if s.strip()]
    if not sizes:
        raise UserError("--sizes names no size (e.g. --sizes 1e7,1e8).")
    from services.launcher.warm import warm_up_kernels
    from services.loader.build.phase_meter import PhaseCost
    from services.loader.build.phase_meter import describe as describe_costs

    print("loading (or compiling) the build, synth and selection kernels ...", flush=True)
    warm_up_kernels()  # what setup.sh does: a view must not measure lod compiling
    work = Path(args.workdir)
    work.mkdir(parents=True, exist_ok=True)
    rows = []
    for n in sizes:
        out = work / f"town-{n}.pcvr"
        print(f"{_fmt_n(n)} points: building {spec(n, args.seed)} into {out} ...", flush=True)
        try:
            r = build(n, args.seed, out, args.memory_limit)
            r["input_rate"] = input_rate(n, args.seed)
            print(
                f"  built in {r['wall']:.1f} s ({r['rate'] / 1e6:.2f} M pts/s), peak {r['peak_rss'] / 2**20:.0f} MB, "
                f"{r['nodes']:,} nodes, {r['bytes_per_point']:.1f} B/pt, input alone {r['input_rate'] / 1e6:.2f} M pts/s",
                flush=True,
            )
            costs = {k: PhaseCost(**c) for k, c in r["costs"].items()}
            print("  " + describe_costs(costs).replace("\n", "\n  "), flush=True)
            if not args.no_view:
                r["view"] = view(out, args)
                v = r["view"]
                print(
                    f"  viewed: {v['frames']} frames at {v['fps']:.1f} fps, select p50 {v['select_ms'].get('p50', 0):.2f} ms, "
                    f"render CPU p50 {v['render_cpu_ms'].get('p50', 0):.2f} ms, load p50/p95 "
                    f"{v['load_ms'].get('p50', 0):.0f}/{v['load_ms'].get('p95', 0):.0f} ms ({v['uploads']} uploads)",
                    flush=True,
                )
        finally:
            if not args.keep:
                shutil.rmtree(out, ignore_errors=True)
        rows.append(r)
    table(rows)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps({"sizes": sizes, "budget": args.budget, "rows": rows}, indent=2))
    if args.plot:
        from services.runtime.sizes import parse_size

        plot(rows, args.plot, parse_size(args.memory_limit, "--memory-limit") / 2**20)
    print("\n== headline ==")
    for line in headline(rows, args.memory_limit):
        print(line)
    print(f"results: {args.out}")
    return 0


if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="python -m bench.scale")
    add_arguments(parser)
    sys.exit(main(parser.parse_args()))
