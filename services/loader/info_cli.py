"""`pcvr info DATASET`: summarise a dataset; `--check` verifies it (exit 1 on any problem).

Under ``--check`` a dataset that exists but cannot be opened (a truncated point file, a broken
meta.json) is one more problem the check found, so it exits 1 like any other; a path that is not
there at all is the user's mistake (exit 2).
"""

from __future__ import annotations

import argparse
import json
import sys

from protocol import exit_codes
from services.runtime.cache_options import add_cache_arguments, apply_cache_arguments
from services.runtime.errors import UserError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "dataset", metavar="DATASET", help="dataset directory written by `pcvr build`, or its s3:// or http(s):// URL"
    )
    parser.add_argument(
        "--check",
        action="store_true",
        help="verify every node and invariant (counts, boxes, splits, readability); "
        "prints OK or one line per problem and exits 1 on any problem",
    )
    parser.add_argument("--json", action="store_true", help="print the summary (and check result) as JSON")
    add_cache_arguments(parser)


def run(args: argparse.Namespace) -> int:
    try:
        return _run(args)
    except BrokenPipeError:  # `pcvr info X | head`: the reader left, nothing went wrong
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


def _run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from protocol.dataset import META_FILE, DatasetError, StorageError
    from protocol.storage import is_url

    from .info import check_report, summarize

    apply_cache_arguments(args)
    if is_url(args.dataset):
        try:  # a URL that is not there, refused or denied is the user's mistake (exit 2), not a problem found
            summarize(args.dataset)
        except StorageError as exc:
            raise UserError(str(exc)) from None
    elif not Path(args.dataset).exists():
        raise UserError(f"{args.dataset}: no such dataset.")
    if Path(args.dataset).is_dir() and not (Path(args.dataset) / META_FILE).exists():
        raise UserError(f"{args.dataset}: not a pcvr dataset (it has no {META_FILE}).")
    if not args.check:
        summary = summarize(args.dataset)
        problems = notes = None
    else:
        try:
            summary = summarize(args.dataset)
            report = check_report(args.dataset)
            problems, notes, count = report.problems, report.notes, report.problem_count
        except DatasetError as exc:
            summary = {"path": args.dataset}
            problems, notes, count = [str(exc)], [], 1
    if args.json:
        if problems is not None:
            summary["check"] = {"ok": not problems, "problems": problems, "notes": notes, "problem_count": count}
        print(json.dumps(summary, indent=2))
    elif problems is not None:
        for line in notes:
            print(f"note: {line}")
        for line in problems:
            print(line)
        if not problems:
            print(
                f"OK: {summary['path']}: {summary['points']:,} points in {summary['nodes']:,} "
                f"node{'s' if summary['nodes'] != 1 else ''}, "
                f"every check passed."
            )
    else:
        print(render(summary))
    if problems:
        print(
            f"pcvr info: {summary['path']} has {count:,} problem{'s' if count != 1 else ''}.",
            file=sys.stderr,
        )
        return exit_codes.FAILED
    return exit_codes.OK


def _mb(n: int) -> str:
    return f"{n / 1e6:,.1f} MB" if n >= 1e5 else f"{n / 1e3:,.1f} kB"


def render(s: dict) -> str:
    lp = s["leaf_points"]
    crs = s["crs"]
    crs_text = "none"
    if crs["epsg"] or crs["name"]:
        crs_text = " -- ".join(t for t in (f"EPSG:{crs['epsg']}" if crs["epsg"] else None, crs["name"]) if t)
    elif crs["has_geotiff_keys"]:
        crs_text = "GeoTIFF keys (user-defined, no EPSG code)"
    bmin, bmax, ext = s["bbox_min"], s["bbox_max"], s["extent"]
    build = ", ".join(f"{k}={v}" for k, v in s["build"].items() if k != "seconds")
    secs = s["build"].get("seconds")
    if isinstance(secs, dict):
        build += "; seconds: " + ", ".join(f"{k} {v}" for k, v in secs.items())
    attrs = ", ".join(f"{a['name']}:{a['dtype']}" for a in s["attributes"]) or "none"
    src = s["source_files"]
    rows = [
        ("dataset", f"{s['path']} (format {s['format_version']})"),
        ("points", f"{s['points']:,}"),
        ("nodes", f"{s['nodes']:,} ({s['leaves']:,} leaves), depth {s['depth']}"),
        ("leaf size", f"min {lp['min']:,} / mean {lp['mean']:,.0f} / max {lp['max']:,} points"),
        ("bbox", "  ".join(f"{a} {lo:.3f} .. {hi:.3f}" for a, lo, hi in zip("xyz", bmin, bmax))),
        ("extent", " x ".join(f"{v:,.2f}" for v in ext)),
        ("scale", " ".join(f"{v:g}" for v in s["scale"]) + "   offset " + " ".join(f"{v:.3f}" for v in s["offset"])),
        ("crs", crs_text),
        (
            "attributes",
            attrs + (f"   (colour {s['rgb_bits']}-bit)" if any(a["name"] == "red" for a in s["attributes"]) else ""),
        ),
        (
            "source",
            f"{s['source_format']}: " + (", ".join(src[:3]) + (f" and {len(src) - 3} more" if len(src) > 3 else "")),
        ),
        ("on disk", f"{_mb(s['size_bytes'])} in {s['files']} files"),
        ("build", build or "-"),
    ]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)
