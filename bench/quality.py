"""`pcvr bench quality`: the speed/accuracy trade of the point budget, measured on a real scan.

Users trade speed for accuracy by lowering the point budget (the dynamic budget does it for them
to hold the frame rate). This says what that buys and what it costs: the real scan
(data/vol_total.laz, built into bench/cache/ like ``pcvr bench render``) is uploaded whole to the
real pipeline, every node resident; from each view the LoD service's own selection
(:func:`services.lod.select`) runs at budgets from 1 % to 100 % of the cloud's points, and each
frame is compared with the same technique's full-detail image (every node in the frustum, no
detail culling); the 100 % row is then the cost of detail culling (``min_node_px``) alone. Speed: points drawn, selection ms, frame ms (best of N glFinish'd frames), the
ratio to full detail. Accuracy, per pixel of the left eye: PSNR of the colour image, holes (pixels
the full image covers and this one does not), and the surface position error where both cover
(relative depth, p95). Three ways to spend the points are compared: fixed 2 px points, the
paper's adaptive point size, and adaptive size with the fill pass (which closes holes after the
fact). Each way is scored against its own full-detail image (what lowering the budget costs with
that way) and against the default way's (adaptive size) full-detail image (how the ways compare).
Plot: bench/out/quality.png (error against frame time, one curve per way, labelled by
budget); JSON beside it. Then the compute point path's image cost beside its speed
(:func:`point_path_cost`; quality_point_paths.json). Measures only; figures go into bench/RESULTS.md by hand.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from bench.render_scenes import cached_dataset

ROOT = Path(__file__).resolve().parents[1]
BUDGETS = (0.01, 0.03, 0.1, 0.3, 1.0)
VARIANTS = (
    ("fixed 2 px", {"point_size": "fixed", "point_size_px": 2.0}),
    ("adaptive size", {"point_size": "adaptive"}),
    ("adaptive + fill", {"point_size": "adaptive", "fill": True}),
)
#: (name, eye position relative to the scan's box centre, in units of its box diagonal; looks at the centre)
VIEWS = (("overview", (-0.55, -0.45, 0.40)), ("close", (-0.16, -0.12, 0.06)))


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--input",
        default=str(ROOT / "data" / "vol_total.laz"),
        help="the scan to measure on (LAS/LAZ or any input pcvr build reads; built once into bench/cache/)",
    )
    p.add_argument(
        "--scale",
        type=float,
        default=0.5,
        help="render scale of the simulated Vive's 1080x1200 per eye (0.5 = 540x600)",
    )
    p.add_argument("--frames", type=int, default=5, help="timed frames per setting (the best one is reported)")
    p.add_argument(
        "--budgets",
        default=",".join(f"{b:g}" for b in BUDGETS),
        help="comma-separated fractions of the cloud's points to try as the point budget",
    )
    p.add_argument("--out", default=str(ROOT / "bench" / "out"), help="folder for quality.png and quality.json")
    p.add_argument(
        "--point-paths-only",
        action="store_true",
        help="only the compute point path's image cost beside its speed (no budget sweep)",
    )


def _upload_all(pipe, ds) -> int:
    """Every node, exactly as the loader writes it into shared memory (services.loader.service)."""
    from protocol.point_layout import SlotLayout
    from services.loader.service import scheme_layout, write_node

    _, slot = scheme_layout("rgb", ds.meta.attribute_names)
    total = 0
    for node in range(len(ds.nodes)):
        buf = bytearray(SlotLayout(slot, int(ds.nodes.own_count[node])).nbytes)
        count, layout, origin, _ = write_node(ds, node, "rgb", memoryview(buf))
        if not pipe.upload(node, layout, count, buf, np.asarray(origin), np.eye(4), int(ds.nodes.depth[node]), "rgb"):
            raise RuntimeError("the benchmark's point pool is too small")
        total += count
    return total


def _eyes(ds, offset):
    from services.render.hmd.optics import VIVE, eye_offset, head_matrix, look_at_angles
    from services.render.pipeline import perspective
    from services.render.point_renderer import EyeView

    lo, hi = ds.nodes.bbox_min[0], ds.nodes.bbox_max[0]
    centre = (lo + hi) / 2
    diag = float(np.linalg.norm(hi - lo))
    pos = centre + np.asarray(offset) * diag
    yaw, pitch = look_at_angles(pos, centre)
    head = head_matrix(pos, yaw, pitch)
    return [
        EyeView(np.linalg.inv(head @ eye_offset(e, VIVE.ipd)), perspective(*VIVE.tangents[e], 0.05), None)
        for e in (0, 1)
    ]


def _common_reference(ds, ctx, eyes, eye_size, total: int):
    """The default pipeline's (adaptive size) full-detail image and depth: the one reference every
    way of spending the points is also scored against, so ways can be compared with each other."""
    from protocol import config as cfgmod
    from services.render.pipeline import PointPipeline

    config = cfgmod.merged(cfgmod.defaults(), {"dynamic_budget": False, **dict(VARIANTS)["adaptive size"]})
    pipe = PointPipeline(ctx, eye_size, config, capacity_points=total + 1024)
    try:
        _upload_all(pipe, ds)
        sel, _ = _select(ds, eyes, eye_size, config, total, full=True)
        return _image(pipe, ctx, eyes, sel)
    finally:
        pipe.release()


def _select(ds, eyes, eye_size, config, budget: int, full: bool):
    from services.lod import CloudView, Eye, SelectionRequest, select

    lod_eyes = tuple(Eye(e.view, e.proj, eye_size, "zero_to_one") for e in eyes)
    resident = {0: np.arange(len(ds.nodes), dtype=np.int64)}
    cfg = dict(config, min_node_px=0.0) if full else config
    req = SelectionRequest.from_config(
        cfg, (CloudView(0, ds.nodes),), lod_eyes, resident=resident, budget_points=budget
    )
    t = time.perf_counter()
    sel = select(req)
    return sel, (time.perf_counter() - t) * 1e3


def _draws(sel):
    from services.render.point_renderer import NodeDraws

    return NodeDraws(sel.draw_node.astype(np.int64), sel.draw_point_size_px.astype(np.float32))


def _frames(pipe, ctx, eyes, selections, frames: int) -> list[float]:
    """Best glFinish'd frame ms of each selection, rendered round-robin: interference on this
    shared machine then hits every one alike, and their ratio holds even when the level drifts."""
    lists = [_draws(s) for s in selections]
    best = [np.inf] * len(lists)
    for d in lists:  # warm-up: llvmpipe compiles the state of a new draw once
        pipe.render(eyes, d)
        ctx.finish()
    for _ in range(frames):
        for i, d in enumerate(lists):
            t = time.perf_counter()
            pipe.render(eyes, d)
            ctx.finish()
            best[i] = min(best[i], time.perf_counter() - t)
    return [b * 1e3 for b in best]


def _image(pipe, ctx, eyes, sel):
    pipe.render(eyes, _draws(sel))
    ctx.finish()
    return pipe.read_eye(0), pipe.read_depth(0)


def image_error(img, depth, ref_img, ref_depth, background=None) -> dict:
    """PSNR (dB) of the RGB image over the pixels either covers; holes and extra coverage as fractions of the reference's covered
    pixels, coverage read off the final colour (not the background colour: the fill pass closes
    holes in colour, not in depth); p50/p95 relative depth (surface position) error where both
    g-buffers hold a point (reverse-Z: d = near / distance)."""
    from services.render.pipeline.colors import BACKGROUND

    bg = np.asarray(BACKGROUND if background is None else background, np.int16)
    cov = np.abs(img[..., :3].astype(np.int16) - bg).max(axis=-1) > 2
    ref_cov = np.abs(ref_img[..., :3].astype(np.int16) - bg).max(axis=-1) > 2
    either = cov | ref_cov  # PSNR over the cloud's pixels: an emptier view must not score higher
    a, b = img[..., :3][either].astype(np.float64), ref_img[..., :3][either].astype(np.float64)
    mse = float(((a - b) ** 2).mean()) if either.any() else 0.0
    n_ref = max(int(ref_cov.sum()), 1)
    both = (depth > 0) & (ref_depth > 0)
    rel = np.abs(ref_depth[both] / depth[both] - 1.0) if both.any() else np.zeros(1)
    return {
        "psnr_db": float("inf") if mse == 0 else float(10 * np.log10(255.0**2 / mse)),
        "holes": float((ref_cov & ~cov).sum() / n_ref),
        "extra": float((cov & ~ref_cov).sum() / n_ref),
        "depth_rel_p50": float(np.percentile(rel, 50)),
        "depth_rel_p95": float(np.percentile(rel, 95)),
    }


def measure(ds, ctx, eye_size, budgets, frames: int, log=print) -> list[dict]:
    from protocol import config as cfgmod
    from services.render.pipeline import PointPipeline

    total = int(ds.nodes.subtree_count[0])
    rows = []
    for vname, offset in VIEWS:
        eyes = _eyes(ds, offset)
        common_img = _common_reference(ds, ctx, eyes, eye_size, total)
        for label, changes in VARIANTS:
            config = cfgmod.merged(cfgmod.defaults(), {"dynamic_budget": False, **changes})
            pipe = PointPipeline(ctx, eye_size, config, capacity_points=total + 1024)
            try:
                _upload_all(pipe, ds)
                ref_sel, _ = _select(ds, eyes, eye_size, config, total, full=True)
                ref_img, ref_depth = _image(pipe, ctx, eyes, ref_sel)
                for frac in budgets:
                    sel, sel_ms = _select(ds, eyes, eye_size, config, max(int(total * frac), 1), full=False)
                    img, depth = _image(pipe, ctx, eyes, sel)
                    err = image_error(img, depth, ref_img, ref_depth)
                    common = image_error(img, depth, *common_img)
                    err.update(psnr_common_db=common["psnr_db"], holes_common=common["holes"])
                    ms, ref_ms = _frames(pipe, ctx, eyes, (sel, ref_sel), frames)
                    rows.append(
                        {
                            "view": vname,
                            "variant": label,
                            "budget": frac,
                            "points": int(sel.points_drawn),
                            "full_points": int(ref_sel.points_drawn),
                            "select_ms": sel_ms,
                            "frame_ms": ms,
                            "full_frame_ms": ref_ms,
                            "speedup": ref_ms / ms,
                            **err,
                        }
                    )
                    r = rows[-1]
                    log(
                        f"  {vname:8s} {label:16s} budget {frac:6.0%}: {r['points']:>8,} pts, {ms:7.1f} ms "
                        f"({r['speedup']:4.1f}x), PSNR {r['psnr_db']:5.1f} dB, holes {r['holes']:6.1%}, "
                        f"depth p95 {r['depth_rel_p95']:.2%}; against the default's full image "
                        f"{r['psnr_common_db']:5.1f} dB, holes {r['holes_common']:6.1%}"
                    )
            finally:
                pipe.release()
    return rows


#: the compute point path's 32-bit word splits tried (depth bits, the rest colour), beside GL_POINTS
DEPTH_BITS = (16, 20, 22)


def point_path_cost(ds, ctx, eye_size, frames: int, log=print) -> list[dict]:
    """The compute point path's image cost beside its speed: per view, the default way (adaptive
    size, full budget) drawn by GL_POINTS and by the compute path at each ``DEPTH_BITS`` split of
    its 32-bit word (a 64-bit word where the driver has 64-bit atomics: then exact), both eyes;
    scored against the GL_POINTS image: PSNR, the colour error where both cover (mean, max per
    channel: the packed colour's rounding), the relative depth error (p95, max: the shortened
    depth), coverage differences, and the frame time of each, best of ``frames``, round-robin."""
    from protocol import config as cfgmod
    from services.render.pipeline import PointPipeline

    total = int(ds.nodes.subtree_count[0])
    rows = []
    for vname, offset in VIEWS:
        eyes = _eyes(ds, offset)
        base = cfgmod.merged(cfgmod.defaults(), {"dynamic_budget": False, **dict(VARIANTS)["adaptive size"]})
        ways = [("gl_points", dict(base, point_path="gl_points"))]
        ways += [
            (f"compute, {b} depth bits", dict(base, point_path="compute", **{"compute.depth_bits": b}))
            for b in DEPTH_BITS
        ]
        pipes = []
        try:
            for _, config in ways:
                pipes.append(PointPipeline(ctx, eye_size, config, capacity_points=total + 1024))
                _upload_all(pipes[-1], ds)
            sel, _ = _select(ds, eyes, eye_size, base, total, full=False)
            images = [_image(p, ctx, eyes, sel) for p in pipes]
            best = [np.inf] * len(pipes)
            for _ in range(frames):
                for i, p in enumerate(pipes):
                    t = time.perf_counter()
                    p.render(eyes, _draws(sel))
                    ctx.finish()
                    best[i] = min(best[i], (time.perf_counter() - t) * 1e3)
            (ref_img, ref_depth), ref_ms = images[0], best[0]
            for (label, _), (img, depth), ms, p in zip(ways, images, best, pipes):
                err = image_error(img, depth, ref_img, ref_depth)
                both = (depth > 0) & (ref_depth > 0)
                dc = np.abs(img[..., :3].astype(np.int16) - ref_img[..., :3])[both]
                rel = np.abs(depth[both] / ref_depth[both] - 1.0) if both.any() else np.zeros(1)
                rows.append(
                    {
                        "view": vname,
                        "path": label,
                        "word_bits": p.point_pass.word_bits if "compute" in label else None,
                        "points": int(sel.points_drawn),
                        "frame_ms": ms,
                        "speedup": ref_ms / ms,
                        "psnr_db": err["psnr_db"],
                        "color_err_mean": float(dc.mean()) if dc.size else 0.0,
                        "color_err_max": int(dc.max()) if dc.size else 0,
                        "depth_rel_p95": float(np.percentile(rel, 95)),
                        "depth_rel_max": float(rel.max()),
                        "coverage_diff": err["holes"] + err["extra"],
                    }
                )
                r = rows[-1]
                log(
                    f"  {vname:8s} {label:24s} {r['points']:>8,} pts, {ms:7.1f} ms ({r['speedup']:4.1f}x GL_POINTS), "
                    f"PSNR {r['psnr_db']:5.1f} dB, colour error mean {r['color_err_mean']:.2f} max {r['color_err_max']}, "
                    f"depth error p95 {r['depth_rel_p95']:.1e} max {r['depth_rel_max']:.1e}, "
                    f"coverage differs {r['coverage_diff']:.2%}"
                )
        finally:
            for p in pipes:
                p.release()
    return rows


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    views = sorted({r["view"] for r in rows}, key=[v for v, _ in VIEWS].index)
    fig, axes = plt.subplots(2, len(views), figsize=(5.5 * len(views), 7), squeeze=False)
    for j, view in enumerate(views):
        for label, _ in VARIANTS:
            rs = [r for r in rows if r["view"] == view and r["variant"] == label]
            ms = [r["frame_ms"] for r in rs]
            axes[0, j].plot(ms, [min(r["psnr_db"], 60.0) for r in rs], "o-", label=label)
            axes[1, j].plot(ms, [100 * r["holes"] for r in rs], "o-", label=label)
            for r in rs:
                axes[0, j].annotate(
                    f"{r['budget']:.0%}",
                    (r["frame_ms"], min(r["psnr_db"], 60.0)),
                    fontsize=7,
                    xytext=(3, 3),
                    textcoords="offset points",
                )
        axes[0, j].set_title(f"{view}: image error against frame time")
        axes[0, j].set_ylabel("PSNR against full detail (dB; identical: 60)")
        axes[1, j].set_ylabel("holes (% of the full image's covered pixels)")
        axes[1, j].set_yscale("symlog", linthresh=0.1)
        axes[1, j].set_xlabel("frame time, ms (llvmpipe; labels: point budget)")
        for ax in axes[:, j]:
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def headline(rows: list[dict]) -> list[str]:
    out = []
    for view, _ in VIEWS:
        for frac in (0.1, 0.03):
            for label, _ in VARIANTS:
                r = next((r for r in rows if r["view"] == view and r["variant"] == label and r["budget"] == frac), None)
                if r:
                    out.append(
                        f"{view}, {label}, budget {frac:.0%}: {r['speedup']:.1f}x faster than full detail "
                        f"({r['frame_ms']:.1f} vs {r['full_frame_ms']:.1f} ms), PSNR {r['psnr_db']:.1f} dB, "
                        f"holes {r['holes']:.1%}, depth p95 {r['depth_rel_p95']:.2%}"
                    )
    return out


def main(args: argparse.Namespace) -> int:
    import moderngl

    from services.render.hmd.optics import VIVE

    try:
        budgets = tuple(float(b) for b in args.budgets.split(","))
    except ValueError:
        budgets = ()
    if not budgets or any(not 0 < b <= 1 for b in budgets):
        raise SystemExit(
            f"pcvr bench quality: --budgets {args.budgets!r}: expected fractions in (0, 1], e.g. 0.01,0.1,1."
        )
    ds = cached_dataset(Path(args.input), quiet=True)
    eye_size = VIVE.eye_size(args.scale)
    ctx = moderngl.create_standalone_context(backend="egl", require=450)
    print(
        f"quality: {Path(args.input).name}, {int(ds.nodes.subtree_count[0]):,} points in {len(ds.nodes)} nodes, "
        f"{eye_size[0]}x{eye_size[1]} per eye, best of {args.frames} frames"
    )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    try:
        rows = [] if args.point_paths_only else measure(ds, ctx, eye_size, budgets, args.frames)
        print("the compute point path's image cost beside its speed (full budget, adaptive size, against GL_POINTS)")
        paths = point_path_cost(ds, ctx, eye_size, args.frames)
    finally:
        ctx.release()
        ds.close()
    (out / "quality_point_paths.json").write_text(json.dumps(paths, indent=1))
    if args.point_paths_only:
        return 0
    (out / "quality.json").write_text(json.dumps(rows, indent=1))
    plot(rows, out / "quality.png")
    print(f"plot: {out / 'quality.png'}")
    for line in headline(rows):
        print(line)
    return 0
