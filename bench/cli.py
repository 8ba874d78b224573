"""`pcvr bench NAME [OPTIONS]`: runs bench/NAME.py, which prints a table and its headline figures.

Benchmarks measure, they never assert: figures go into bench/RESULTS.md by hand, with the
command that produced them. Each module exposes ``add_arguments(parser)`` and ``main(args)``.
"""

from __future__ import annotations

import argparse
import importlib

BENCHMARKS = {
    "build": "kd-tree build throughput (points/s) and peak memory for 1M-50M synthetic points",
    "lod": "LoD selection time per frame for 1k-1M node hierarchies, and the budget controller's hold",
    "runtime": "render-process CPU time per frame, pose-to-draw-list and node load latency, loader MB/s",
    "render": "the paper's Tables 1 and 2: ms/frame per technique against a bare GL_POINTS floor",
    "quality": "the speed/accuracy trade of the point budget: frame time against image error on a real scan",
    "stability": "numerical stability: image and measure error against offset (0-1e8 m), reverse-Z depth ordering",
    "desktop": "frame times of the desktop view in a real window (Xvfb) at 1280x800, and its README screenshots",
    "requires": "only what a scene requires: bytes read per node per colour scheme, g-buffer targets per pass combination, shader variants and the frame cost of a disabled technique",
    "fuzz": "mutated LAS/LAZ, PLY, XYZ/CSV, E57 inputs and damaged datasets against build, info --check and the loader",
    "soak": "a run under random SIGKILL/SIGSTOP of each service and three API clients' valid and malformed requests: restarts, render stalls, segments left, unanswered requests, RSS",
    "scale": "a synthetic town of 1e7, 1e8 and 1e9 points built at --memory-limit 680M (s, points/s, peak RSS, bytes/point) and viewed at one fixed budget on one head path (LoD selection, render CPU per frame, node load latency)",
    "remote": "node load latency p50/p95 and MB/s from local disk (pread against the old mmap reader), loopback S3 (moto) and HTTP, cold and warm block cache",
    "balance": "how evenly the build's seek sample places its buckets on a synthetic town, by run length: the largest bucket against its share of the memory limit",
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "name", choices=sorted(BENCHMARKS), metavar="NAME", help="; ".join(f"{k}: {v}" for k, v in BENCHMARKS.items())
    )
    p.add_argument(
        "options", nargs=argparse.REMAINDER, help="options of the benchmark itself (see pcvr bench NAME --help)"
    )


def run(args: argparse.Namespace) -> int:
    from services.launcher.cli import HelpFormatter

    module = importlib.import_module(f"bench.{args.name}")
    parser = argparse.ArgumentParser(
        prog=f"pcvr bench {args.name}", description=BENCHMARKS[args.name], formatter_class=HelpFormatter
    )
    module.add_arguments(parser)
    return int(module.main(parser.parse_args(args.options)) or 0)
