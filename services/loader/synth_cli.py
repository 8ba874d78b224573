"""`pcvr synth`: write a synthetic urban LiDAR scene of any size (see :mod:`services.loader.synth`)."""

from __future__ import annotations

import argparse
import sys
import time

from services.runtime.sizes import parse_count


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("output", metavar="OUT.las|laz", help="file to write (.las or .laz; replaced atomically)")
    parser.add_argument(
        "--points",
        "-n",
        type=parse_count,
        required=True,
        help="number of points to generate (e.g. 1000000, 10M, 2.5e7)",
    )
    parser.add_argument("--seed", type=int, default=0, help="random seed: same seed and count, same file")
    parser.add_argument("--chunk", type=parse_count, default=1_000_000, help="largest number of points per write")
    parser.add_argument(
        "--point-format",
        type=int,
        default=3,
        choices=(0, 1, 2, 3, 6, 7, 8),
        help="LAS point format (0-3 write LAS 1.2, 6-8 write LAS 1.4)",
    )
    parser.add_argument("--scale", type=float, default=0.001, help="coordinate resolution in metres")
    parser.add_argument(
        "--origin",
        type=float,
        nargs=3,
        metavar=("E", "N", "H"),
        default=None,
        help="south-west corner easting, northing and mean terrain height in EPSG:32632 "
        "metres (default 500000 5400000 250)",
    )
    parser.add_argument(
        "--order",
        choices=("scan", "random"),
        default="scan",
        help="order of the points in the file: scan sweeps the town along a Z-order curve, as a survey "
        "delivered in strips or tiles is ordered; random puts each point anywhere (a build's worst case)",
    )
    parser.add_argument("--quiet", "-q", action="store_true", help="print nothing but errors")


def run(args: argparse.Namespace) -> int:
    from .synth import synthesize

    t0 = time.perf_counter()
    last = [0.0]

    def progress(done: int, total: int) -> None:
        now = time.perf_counter()
        if not args.quiet and sys.stderr.isatty() and (now - last[0] > 0.5 or done == total):
            last[0] = now
            print(f"\r  {done:,} / {total:,} points", end="", file=sys.stderr, flush=True)

    report = synthesize(
        args.output,
        args.points,
        seed=args.seed,
        chunk=args.chunk,
        point_format=args.point_format,
        scale=args.scale,
        origin=tuple(args.origin) if args.origin else None,
        progress=progress,
        order=args.order,
    )
    dt = time.perf_counter() - t0
    if not args.quiet:
        if sys.stderr.isatty():
            print(file=sys.stderr)
        print(
            f"wrote {report['points']:,} points to {report['path']} in {dt:.2f} s "
            f"({report['points'] / max(dt, 1e-9) / 1e6:.2f} M points/s): {report['side_m']:.0f} m square, "
            f"{report['buildings']} buildings, {report['trees']} trees, {report['poles']} poles, EPSG:32632"
        )
    return 0
