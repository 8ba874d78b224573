"""`pcvr export DATASET -o OUT.las|laz`: points back to LAS/LAZ (see :mod:`services.loader.export`)."""

from __future__ import annotations

import argparse
import sys
import time

from services.runtime.cache_options import add_cache_arguments, apply_cache_arguments


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "dataset", metavar="DATASET", help="dataset directory written by `pcvr build`, or its s3:// or http(s):// URL"
    )
    parser.add_argument(
        "-o",
        "--output",
        required=True,
        metavar="OUT.las|laz",
        help="file to write (.las or .laz); written beside the target and renamed when complete",
    )
    parser.add_argument(
        "--bbox",
        type=float,
        nargs="+",
        metavar="V",
        default=None,
        help="only points inside xmin ymin xmax ymax [zmin zmax] (world units, bounds included)",
    )
    parser.add_argument(
        "--level",
        type=int,
        default=None,
        metavar="N",
        help="only the LoD down to depth N (root = 0): a thinned but complete overview",
    )
    parser.add_argument("--quiet", "-q", action="store_true", help="print nothing but errors")
    add_cache_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from .export import export

    apply_cache_arguments(args)
    t0 = time.perf_counter()
    report = export(args.dataset, args.output, bbox=args.bbox, level=args.level)
    if not args.quiet:
        dt = time.perf_counter() - t0
        print(
            f"wrote {report['points']:,} points from {report['nodes']:,} nodes to {report['output']} "
            f"(LAS {report['version']} point format {report['point_format']}) in {dt:.2f} s",
            file=sys.stdout,
        )
    return 0
