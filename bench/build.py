"""`pcvr bench build`: kd-tree build throughput and peak memory on synthetic urban LAS files.

Each build runs in its own child process (`pcvr build` semantics through build_dataset) so its
peak RSS (VmHWM) is its own, with numba's compile cache warmed first so the figure is the build's;
"own" is the peak anonymous memory (RSS less the shared-library pages the process faulted in).
Reports points/s, peak RSS and how time grows with n (the exponent of a log-log fit), and the
issue's bar: the 20M-point LAS 1.2 / point format 3 / scale 0.001 file at --memory-limit 680M.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

BAR_POINTS_PER_S = 2.85e6
BAR_PEAK_MB = 680


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--sizes",
        default="1M,10M,20M,50M",
        help="synthetic cloud sizes to build (K/M suffixes); 20M is the issue's bar",
    )
    p.add_argument("--memory-limit", default="680M", help="--memory-limit passed to every build")
    p.add_argument("--cache", default="bench/cache", help="where generated LAS inputs are kept between runs")
    p.add_argument("--repeat", type=int, default=1, help="builds per size (the best is reported)")
    p.add_argument("--plot", default="bench/out/build.png", help="PNG plot of time and memory against n")
    p.add_argument("--keep", action="store_true", help="keep the built datasets")


def _input(cache: Path, n: int) -> Path:
    from services.loader.synth import synthesize

    path = cache / f"synth_{n}.las"
    if not path.exists():
        tmp = path.with_suffix(".partial.las")
        t = time.perf_counter()
        synthesize(str(tmp), n, seed=1, point_format=3, scale=0.001)
        os.replace(tmp, path)
        print(f"  generated {path} ({n:,} points) in {time.perf_counter() - t:.1f} s", flush=True)
    return path


ROOT = Path(__file__).resolve().parents[1]
CHILD = """
import json, sys, time
from services.loader.build import build_dataset
t = time.perf_counter()
r = build_dataset([sys.argv[1]], sys.argv[2], memory_limit=sys.argv[3], force=True)
print(json.dumps({"points": r.points, "nodes": r.nodes, "depth": r.depth, "buckets": r.buckets,
                  "seconds": time.perf_counter() - t, "peak_rss": r.peak_rss, "peak_anon": r.peak_anon,
                  "phases": r.phases, "bucket_fill": r.largest_bucket_fill, "costs": {k: c.to_json() for k, c in r.costs.items()}}))
"""


def build_in_child(source: str, out: Path, limit: str) -> dict:
    """``build_dataset(source)`` in a fresh interpreter (its peak memory is the build's alone):
    the build's report, and ``wall`` (interpreter start and imports included)."""
    # Flush what the generator (or the last build) left dirty, so this build does not pay for
    # another's writeback; the build's own writes stay in the measurement.
    os.sync()
    t = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-c", CHILD, str(source), str(out), limit], cwd=ROOT, capture_output=True, text=True
    )
    if proc.returncode != 0:
        raise RuntimeError(f"the build of {source} failed: {proc.stderr.strip()[-2000:]}")
    rec = json.loads(proc.stdout.strip().splitlines()[-1])
    rec["wall"] = time.perf_counter() - t
    return rec


def main(args: argparse.Namespace) -> int:
    from services.loader.build import kernels
    from services.runtime.sizes import parse_count

    kernels.warm_up()
    cache = Path(args.cache)
    cache.mkdir(parents=True, exist_ok=True)
    sizes = [parse_count(s) for s in args.sizes.split(",") if s.strip()]
    rows = []
    for n in sizes:
        src = _input(cache, n)
        out = cache / f"synth_{n}.pcvr"
        best = None
        for _ in range(max(args.repeat, 1)):
            rec = build_in_child(src, out, args.memory_limit)
            if best is None or rec["wall"] < best["wall"]:
                best = rec
        best["n"] = n
        rows.append(best)
        print(
            f"  {n:>12,} points: {best['wall']:7.2f} s wall, {n / best['wall'] / 1e6:5.2f} M pts/s, "
            f"peak {best['peak_rss'] / 2**20:6.0f} MB (own {best['peak_anon'] / 2**20:.0f}), {best['nodes']:,} nodes, depth {best['depth']}, "
            f"{best['buckets']} buckets, phases {json.dumps({k: round(v, 2) for k, v in best['phases'].items()})}",
            flush=True,
        )
        if not args.keep:
            import shutil

            shutil.rmtree(out, ignore_errors=True)
    print()
    print(f"{'points':>12} {'wall s':>8} {'M pts/s':>8} {'peak MB':>8} {'own MB':>7} {'nodes':>7} {'depth':>5}")
    for r in rows:
        print(
            f"{r['n']:>12,} {r['wall']:8.2f} {r['n'] / r['wall'] / 1e6:8.2f} {r['peak_rss'] / 2**20:8.0f} "
            f"{r['peak_anon'] / 2**20:7.0f} {r['nodes']:>7,} {r['depth']:>5}"
        )
    if len(rows) >= 2:
        # the smallest size is dominated by start-up (interpreter, imports, kernels from cache):
        # leave it out of the fit when there are enough others
        fit = rows[1:] if len(rows) >= 3 else rows
        xs = [math.log(r["n"]) for r in fit]
        ys = [math.log(r["wall"]) for r in fit]
        mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
        slope = sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / max(sum((x - mx) ** 2 for x in xs), 1e-12)
        print(f"time grows as n^{slope:.2f} between {fit[0]['n']:,} and {fit[-1]['n']:,} points")
    _plot(rows, args.plot)
    bar = [r for r in rows if r["n"] == 20_000_000]
    if bar:
        r = bar[0]
        rate, peak = r["n"] / r["wall"], r["peak_rss"] / 2**20
        print(
            f"bar (20M, LAS 1.2 PF3, scale 0.001, --memory-limit {args.memory_limit}): "
            f"{rate / 1e6:.2f} M pts/s (bar {BAR_POINTS_PER_S / 1e6:.2f}: {'met' if rate >= BAR_POINTS_PER_S else 'MISSED'}), "
            f"peak {peak:.0f} MB (bar {BAR_PEAK_MB}: {'met' if peak <= BAR_PEAK_MB else 'MISSED'})"
        )
    return 0


def _plot(rows: list[dict], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.5))
    n = [r["n"] / 1e6 for r in rows]
    a.plot(n, [r["n"] / r["wall"] / 1e6 for r in rows], "o-")
    a.axhline(BAR_POINTS_PER_S / 1e6, color="r", ls="--", label="bar 2.85 M/s")
    a.set_xlabel("points (M)")
    a.set_ylabel("M points/s (wall)")
    a.set_xscale("log")
    a.legend()
    b.plot(n, [r["peak_rss"] / 2**20 for r in rows], "o-")
    b.axhline(BAR_PEAK_MB, color="r", ls="--", label="bar 680 MB")
    b.set_xlabel("points (M)")
    b.set_ylabel("peak RSS (MB)")
    b.set_xscale("log")
    b.legend()
    fig.suptitle("pcvr build: synthetic urban LAS 1.2 PF3, scale 0.001")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    print(f"plot: {path}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="python -m bench.build")
    add_arguments(parser)
    sys.exit(main(parser.parse_args()))
