"""`pcvr bench render`: the paper's Tables 1 and 2 on this machine, against a bare GL_POINTS floor.

Three scenes like the paper's (Fig. 9): a close-up and a zoomed-out view of a large outdoor cloud
(synthetic terrain + buildings, two LoD levels of tiles), and a close-up of a compact real scan
(data/vol_total.laz, 498,868 points, built with services.loader.build into bench/cache/ and selected
by services.lod, as the running system does). The draw set is selected once per scene (scenes 1-2:
frustum of both eyes, coarse tiles far away, nearest first up to a fixed budget; scene 3: the LoD
service's SelectionRequest with every node resident; dynamic budget off, as in the paper), then
every technique of Tables 1 and 2 is rendered alone on top of the default (all techniques off, fixed 2 px square points, nodes in storage order), reporting
ms/frame (best of N glFinish'd wall times, and the GL timer query), the ratio to the default and the points
drawn. The floor is one plain glDrawArrays(GL_POINTS) per eye of the same points, pre-transformed
to one float32 frame. Separately: the render process's CPU time per frame at 50..5,000 nodes.
Also the compute-shader point path (point_path = compute) against GL_POINTS at 1 px and at the
adaptive sizes, in points per second of both eyes and as a ratio. Measures only; figures go into bench/RESULTS.md by hand.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from bench.render_cpu import cpu_scaling
from bench.render_report import contact_sheet, headlines, plot, table
from bench.render_scenes import EYE_SIZE, paper_scenes, real_scan
from bench.render_sweep import EARLY_Z, POINT_PATH_ROWS, run_scene


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--frames", type=int, default=4, help="measured rounds (frames per technique, best of)")
    p.add_argument("--points", type=int, default=4_000_000, help="points in the synthetic outdoor cloud")
    p.add_argument("--budget", type=int, default=800_000, help="fixed point budget of scene 1 (scene 2: half)")
    p.add_argument(
        "--scan",
        type=Path,
        default=Path(__file__).resolve().parent.parent / "data" / "vol_total.laz",
        help="the compact real scan of scene 3 (built once into bench/cache/)",
    )
    p.add_argument(
        "--plot",
        type=Path,
        default=Path(__file__).resolve().parent / "out" / "render.png",
        help="PNG plot of CPU ms per technique and scene (a second PNG shows each row's image)",
    )
    p.add_argument("--quick", action="store_true", help="small scenes, one frame each (smoke run)")
    p.add_argument("--json", type=Path, default=None, help="also write every row and headline as JSON here")
    p.add_argument("--no-scan", action="store_true", help="leave out scene 3 (the real scan)")
    p.add_argument(
        "--point-paths-only",
        action="store_true",
        help="only the floor, the default and the GL_POINTS / compute rows of each scene (with per-stage times)",
    )
    p.add_argument("--scenes", default="123", help="which scenes to run, e.g. 23 (default: all three)")


def main(args: argparse.Namespace) -> int:
    import moderngl

    log = lambda s: print(s, flush=True)
    ctx = moderngl.create_standalone_context(backend="egl", require=450)
    log(f"pcvr bench render on {ctx.info['GL_RENDERER']}, {EYE_SIZE[0]}x{EYE_SIZE[1]} per eye")
    points, budget, frames = (args.points, args.budget, args.frames)
    if args.quick:
        points, budget, frames = 200_000, 100_000, 1
    scenes = [s for k, s in zip("12", paper_scenes(points, budget)) if k in args.scenes]
    if args.scan.exists() and not args.no_scan and "3" in args.scenes:
        s3 = real_scan(args.scan)
        if args.quick:
            s3.budget = 100_000
        scenes.append(s3)
    rows = POINT_PATH_ROWS if args.point_paths_only else None
    results = []
    for scene in scenes:
        log(f"{scene.name}")
        results.append(run_scene(ctx, scene, frames, log, techniques=rows))
        log(f"  ({results[-1]['seconds']:.0f} s)")
    ez, scaling = None, None
    if not args.point_paths_only and "1" in args.scenes:
        log("early-z check (fragment-bound: 8 px points), scene 1")
        ez = run_scene(ctx, scenes[0], frames, log, techniques=[(k, 3, v) for k, v in EARLY_Z])
    if not args.point_paths_only:
        scaling = cpu_scaling(ctx, frames=10 if args.quick else 30)
    log("")
    log(table(results))
    log("")
    lines: list[str] = []
    headlines(results, ez, scaling, lambda line: (lines.append(line), log(line)))
    if args.json:
        import json

        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(
            json.dumps(
                {
                    "gl_renderer": ctx.info["GL_RENDERER"],
                    "eye_size": EYE_SIZE,
                    "points": points,
                    "budget": budget,
                    "scenes": [{k: v for k, v in r.items() if k != "images"} for r in results],
                    "early_z": {k: v for k, v in ez.items() if k != "images"} if ez else None,
                    "cpu_scaling": scaling,
                    "headlines": lines,
                },
                indent=1,
                default=_jsonable,
            )
        )
    plot(results, args.plot)
    sheet = args.plot.with_name(args.plot.stem + "_images.png")
    contact_sheet(results, sheet)
    log(f"plot: {args.plot}; images: {sheet}")
    return 0


def _jsonable(v):
    """numpy scalars and small arrays, paths; anything else as its text."""
    import numpy as np

    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist() if v.size <= 64 else f"<array {v.shape} {v.dtype}>"
    return str(v)


run = main

if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="python -m bench.render", description=__doc__.splitlines()[0])
    add_arguments(parser)
    sys.exit(main(parser.parse_args()))
