"""`pcvr bench balance`: how evenly the build's seek sample places its buckets, by run length.

The out-of-core build places its buckets' bounds with a top kd-tree over a sample taken by
seeking: ``SAMPLE_TARGET`` records in runs of ``run`` consecutive records spread over the input.
A survey's file holds each patch of ground together, so a run samples one patch, and too few runs
leave patches unsampled: a bucket then holds more than its share of the memory limit. For each
run length this builds the top tree as the build would, routes an independent reference sample
(many short runs) through it, and reports the largest bucket against its cap (1.0 = the bucket
holds exactly the points the limit allows it).
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--points", default="1e9", help="points of the synthetic town (1e9, 10M, ...)")
    p.add_argument("--order", choices=("scan", "random"), default="scan", help="order of the town's points")
    p.add_argument("--buckets", type=int, default=1024, help="buckets the top tree aims at (1e9 at 680M: 1024)")
    p.add_argument("--runs", default="512,8", help="run lengths to compare, comma-separated")
    p.add_argument("--reference", type=int, default=2_000_000, help="points of the reference sample")
    p.add_argument("--seed", type=int, default=1, help="seed of the synthetic town")


def _xyz(raw: np.ndarray) -> np.ndarray:
    return np.stack([raw["X"], raw["Y"], raw["Z"]], axis=1).astype(np.int32)


def largest_fill(sample: np.ndarray, reference: np.ndarray, buckets: int) -> tuple[int, float, float]:
    """(buckets, largest, p99) of the reference's points per bucket of the sample's top tree,
    against the cap the build gives a bucket (its leaf size's share of the points)."""
    from services.loader.build.assemble import TopTree

    leaf = max(len(sample) // buckets, 1)
    routing = TopTree.from_sample(sample, leaf).routing()
    ids = routing.assign(*(np.ascontiguousarray(reference[:, a]) for a in range(3)), 0)
    counts = np.bincount(ids, minlength=routing.buckets)
    cap = leaf / len(sample) * len(reference)
    return routing.buckets, counts.max() / cap, float(np.percentile(counts, 99)) / cap


def main(args: argparse.Namespace) -> int:
    from services.loader.build.inputs import SAMPLE_TARGET
    from services.loader.synth_source import SynthSource
    from services.runtime.sizes import parse_count

    src = SynthSource(f"synth:town?points={parse_count(args.points)}&seed={args.seed}&order={args.order}")
    t = time.perf_counter()
    reference = _xyz(src.sample_blocks(args.reference // 4, 4))
    print(f"reference: {len(reference):,} points in runs of 4 ({time.perf_counter() - t:.0f} s)", flush=True)
    lines = []
    for run in (int(r) for r in args.runs.split(",")):
        sample = _xyz(src.sample_blocks(max(SAMPLE_TARGET // run, 1), run))
        n, top, p99 = largest_fill(sample, reference, args.buckets)
        lines.append(
            f"runs of {run} ({max(SAMPLE_TARGET // run, 1):,} runs): {n} buckets, "
            f"largest {top:.2f}x its cap, p99 {p99:.2f}x"
        )
        print(lines[-1], flush=True)
    print(f"\n== headline ({args.points} points, {args.order} order) ==")
    print("\n".join(lines))
    return 0
