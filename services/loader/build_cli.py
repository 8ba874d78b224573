"""`pcvr build INPUT... -o DATASET`: the command-line face of services.loader.build."""

from __future__ import annotations

import argparse
import sys

from services.runtime.errors import UserError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "inputs",
        nargs="+",
        metavar="INPUT",
        help="LAS/LAZ (1.0-1.4, any point format), COPC, PLY, XYZ/TXT/CSV or E57 files; "
        "several files (tiles) make one cloud",
    )
    p.add_argument(
        "-o", "--output", required=True, metavar="DATASET", help="dataset directory to write (conventionally NAME.pcvr)"
    )
    p.add_argument(
        "--leaf-size",
        type=int,
        default=20_000,
        help="most points a leaf node holds; smaller leaves give finer LoD and more nodes",
    )
    p.add_argument(
        "--sample-size",
        type=int,
        default=None,
        help="points an inner node keeps as its representative subset (default: leaf size / 4)",
    )
    p.add_argument(
        "--memory-limit",
        default="1G",
        help="peak memory the build may use (e.g. 680M, 4G); larger inputs are spilled to per-subtree buckets on disk",
    )
    p.add_argument(
        "--attributes",
        default=None,
        help="comma-separated attributes to keep (default: every attribute present), e.g. red,green,blue,classification",
    )
    p.add_argument(
        "--scale",
        type=float,
        default=None,
        help="quantization step in metres for float inputs (PLY, XYZ/CSV, E57); default 0.001",
    )
    p.add_argument(
        "--columns",
        default=None,
        help="XYZ/TXT/CSV column mapping, by position (x,y,z,_,intensity) or by index or "
        "header name (x=0,y=1,z=2,red=3); default: header names or the usual layouts",
    )
    p.add_argument(
        "--strict", action="store_true", help="refuse inputs with NaN or infinite coordinates instead of dropping them"
    )
    p.add_argument("--force", action="store_true", help="replace DATASET if it exists")
    p.add_argument(
        "--workers",
        type=int,
        default=2,
        help="tasks run in parallel here; with --scheduler, buckets are still sized so this many fit --memory-limit",
    )
    p.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="run the build's tasks on a dask.distributed cluster: a scheduler address (tcp://host:8786) "
        "or local:N for a cluster of N worker processes on this machine; workers must reach the inputs "
        "and the output (see README, 'Building on a Dask cluster')",
    )
    p.add_argument(
        "--spill-dir",
        default=None,
        metavar="DIR",
        help="where the out-of-core spill goes (about the input's size in raw records): by default beside "
        "the dataset being written; with --scheduler on several machines, a directory every worker reaches",
    )
    p.add_argument(
        "--quiet", "-q", action="store_true", help="no progress bar (also off when stderr is not a terminal)"
    )


def _fill(report) -> str:
    if report.buckets < 2:
        return ""
    return f" (the largest {report.largest_bucket_fill:.2f}x a bucket's share of the memory limit)"


def run(args: argparse.Namespace) -> int:
    import signal

    from services.loader.build import build_dataset
    from services.loader.build.phase_meter import describe

    def interrupted(signum, frame):  # SIGTERM cleans up like Ctrl-C: no half-written dataset
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, interrupted)

    attrs = tuple(a.strip() for a in args.attributes.split(",") if a.strip()) if args.attributes else None
    if args.workers < 1:
        raise UserError(f"--workers must be at least 1 (got {args.workers}).")
    report = build_dataset(
        args.inputs,
        args.output,
        leaf_size=args.leaf_size,
        sample_size=args.sample_size,
        memory_limit=args.memory_limit,
        force=args.force,
        attributes=attrs,
        strict=args.strict,
        quiet=args.quiet,
        scale=args.scale,
        workers=args.workers,
        columns=args.columns,
        scheduler=args.scheduler,
        spill_dir=args.spill_dir,
    )
    if report.dropped_nonfinite:
        print(
            f"pcvr build: dropped {report.dropped_nonfinite:,} points with NaN or infinite coordinates "
            f"(use --strict to refuse such input).",
            file=sys.stderr,
        )
    print(
        f"built {report.output}: {report.points:,} points in {report.nodes:,} nodes, depth {report.depth}, "
        f"{report.buckets} subtree(s){_fill(report)}, {report.seconds:.2f} s ({report.points_per_second / 1e6:.2f} M points/s), "
        f"peak memory {report.peak_rss / 2**20:.0f} MB"
    )
    if not args.quiet:
        print(f"pcvr build: where the time and memory went\n{describe(report.costs)}", file=sys.stderr)
    return 0
