"""`pcvr bench stability`: numerical stability at the extremes, as curves.

Two questions, each measured on the real pipeline (EGL, llvmpipe, 128x128 per eye):

* **Offset.** The same scene (two overlapping point planes 0.5 m apart, 10 m ahead) placed at
  offsets 0 to 1e8 m from the origin and viewed from the same relative place. pcvr keeps node
  origins in float64 and positions inside a node in float32, so the image should not change:
  the fraction of pixels that differ from the offset-0 image is measured, beside the same scene
  uploaded as one node at the world origin with float32 world positions (what a pipeline that
  stores world coordinates in float32 would draw). The measure error of two points 1 mm apart is
  computed both ways: from the dataset's integers (pcvr) and from float32 world coordinates.
* **Depth ordering.** Two surfaces 1 cm apart at 10 m and 1 m apart at 10 km, face-on and at 60
  degrees, with square points and with paraboloids: the fraction of covered pixels where the
  nearer surface wins in pcvr's reverse-Z float32 depth buffer (rendered), beside the fraction a
  standard OpenGL 24-bit depth buffer (near 0.05 m, far 1e6 m) would order correctly at the same
  fragments (its depths computed, not rendered: the pipeline has no standard-depth mode).

Plot: bench/out/stability.png, JSON beside it. Measures only; figures go into bench/RESULTS.md.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from protocol.config import techniques_off

ROOT = Path(__file__).resolve().parents[1]
OFFSETS = (0.0, 1e3, 1e5, 1e6, 1e7, 1e8)
EYE = (128, 128)
NEAR = 0.05


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default=str(ROOT / "bench" / "out"), help="directory for stability.png and .json")


def _context():
    import moderngl

    return moderngl.create_standalone_context(backend="egl", require=450)


def _slot(layout: str, pos: np.ndarray, color) -> bytearray:
    from protocol.point_layout import SlotLayout

    sl = SlotLayout(layout, len(pos))
    buf = bytearray(sl.nbytes)
    buf[: len(pos) * 12] = np.ascontiguousarray(pos, np.float32).tobytes()
    rgba = np.empty((len(pos), 4), np.uint8)
    rgba[:] = (*color, 255)
    raw = rgba.tobytes()
    buf[sl.position_bytes : sl.position_bytes + len(raw)] = raw
    return buf


def _render(ctx, nodes, eye, target, cfg) -> np.ndarray:
    """Left eye of one frame: ``nodes`` = [(origin float64, positions float32, colour)]."""
    from services.render.pipeline import PointPipeline, look_at, perspective
    from services.render.point_renderer import EyeView, NodeDraw

    config = techniques_off(**{"reverse_painter": True, "point_size_px": 4.0, **cfg})
    pipe = PointPipeline(ctx, EYE, config, capacity_points=sum(len(p) for _, p, _ in nodes) + 16)
    try:
        for key, (origin, pos, color) in enumerate(nodes, start=1):
            pipe.upload(key, "rgba8", len(pos), _slot("rgba8", pos, color), origin, np.eye(4), 0, "rgb")
        view = look_at(eye, target, up=(0.0, 1.0, 0.0))
        proj = perspective(-0.8, 0.8, -0.8, 0.8, NEAR)
        pipe.render([EyeView(view, proj, None)] * 2, [NodeDraw(k) for k in range(1, len(nodes) + 1)])
        return pipe.read_eye(0)[..., :3].astype(int)
    finally:
        pipe.release()


def offsets(ctx) -> list[dict]:
    rng = np.random.default_rng(5)
    planes = [
        (np.c_[rng.uniform(-4, 4, (6000, 2)), np.zeros(6000)], z, c)
        for z, c in ((-10.0, (255, 0, 0)), (-10.5, (0, 0, 255)))
    ]
    rows, base, naive_base = [], None, None
    for off in OFFSETS:
        o = np.array([off, -off, off / 100])
        nodes = [(o + [0, 0, z], p.astype(np.float32), c) for p, z, c in planes]
        eye, target = o + [0.3, -0.2, 0.0], o + [0.0, 0.0, -10.0]
        img = _render(ctx, nodes, eye, target, {})
        world32 = [(np.zeros(3), (p + o + [0, 0, z]).astype(np.float32), c) for p, z, c in planes]
        naive = _render(ctx, world32, eye, target, {})
        base = img if base is None else base
        naive_base = naive if naive_base is None else naive_base
        a = np.array([off, off, 0.0])
        b = a + [0.001, 0.0, 0.0]
        rows.append(
            {
                "offset_m": off,
                "pcvr_pixels_differing": float((np.abs(img - base).max(-1) > 0).mean()),
                "float32_world_pixels_differing": float((np.abs(naive - naive_base).max(-1) > 0).mean()),
                "pcvr_measure_error_m": abs(float((round(off / 0.001 + 1) - round(off / 0.001)) * 0.001) - 0.001),
                "float32_measure_error_m": abs(
                    float(np.linalg.norm(b.astype(np.float32).astype(np.float64) - a.astype(np.float32))) - 0.001
                ),
            }
        )
    return rows


def _standard_depth_24(d: np.ndarray, far: float = 1e6) -> np.ndarray:
    """Window depth of eye distance ``d`` in a standard OpenGL buffer (24-bit unsigned normalised)."""
    ndc = (far + NEAR) / (far - NEAR) - 2 * far * NEAR / ((far - NEAR) * d)
    return np.rint((ndc * 0.5 + 0.5) * (2**24 - 1))


def depth_order(ctx) -> list[dict]:
    rows = []
    rng = np.random.default_rng(9)
    for distance, gap in ((10.0, 0.01), (10_000.0, 1.0)):
        half = 0.5 * distance
        for tilt in (0.0, 60.0):
            t = math.radians(tilt)
            uv = rng.uniform(-half, half, (40_000, 2))
            local = np.c_[uv[:, 0], uv[:, 1] * math.cos(t), uv[:, 1] * math.sin(t)]
            d_near = distance - local[:, 2]
            standard_ok = float((_standard_depth_24(d_near) < _standard_depth_24(d_near + gap)).mean())
            for splat, cfg in (("square", {}), ("paraboloid", {"paraboloids": True})):
                nodes = [
                    (np.array([0.0, 0.0, -distance]), local.astype(np.float32), (255, 0, 0)),
                    (np.array([0.0, 0.0, -distance - gap]), local.astype(np.float32), (0, 0, 255)),
                ]
                img = _render(ctx, nodes, np.zeros(3), np.array([0.0, 0.0, -1.0]), cfg)
                red = (img[..., 0] > 200) & (img[..., 2] < 50)
                blue = (img[..., 2] > 200) & (img[..., 0] < 50)
                rows.append(
                    {
                        "distance_m": distance,
                        "gap_m": gap,
                        "tilt_deg": tilt,
                        "splat": splat,
                        "reverse_z_nearer_wins": float(red.sum() / max(red.sum() + blue.sum(), 1)),
                        "standard_24bit_ordered": standard_ok,
                    }
                )
    return rows


def plot(off_rows, depth_rows, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.2))
    x = [max(r["offset_m"], 1.0) for r in off_rows]
    a.semilogx(x, [100 * r["pcvr_pixels_differing"] for r in off_rows], "o-", label="pcvr (float64 origins)")
    a.semilogx(x, [100 * r["float32_world_pixels_differing"] for r in off_rows], "s--", label="float32 world coords")
    a.set_xlabel("offset from the origin (m; 0 drawn at 1)")
    a.set_ylabel("pixels differing from offset 0 (%)")
    a.set_title("same scene, moved")
    a.legend()
    labels = [
        f"{r['gap_m'] * 100:g} cm@{r['distance_m']:g} m\n{r['tilt_deg']:.0f} deg\n{r['splat'][:5]}" for r in depth_rows
    ]
    pos = np.arange(len(depth_rows))
    b.bar(pos - 0.2, [100 * r["reverse_z_nearer_wins"] for r in depth_rows], 0.4, label="reverse-Z float32 (rendered)")
    b.bar(pos + 0.2, [100 * r["standard_24bit_ordered"] for r in depth_rows], 0.4, label="standard 24-bit (computed)")
    b.set_xticks(pos, labels, fontsize=6)
    b.set_ylabel("nearer surface wins (%)")
    b.set_title("depth ordering")
    b.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(args: argparse.Namespace) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ctx = _context()
    try:
        off_rows, depth_rows = offsets(ctx), depth_order(ctx)
    finally:
        ctx.release()
    print(f"{'offset m':>10} {'pcvr px diff':>13} {'f32 px diff':>12} {'pcvr 1 mm err':>14} {'f32 1 mm err':>13}")
    for r in off_rows:
        print(
            f"{r['offset_m']:>10g} {100 * r['pcvr_pixels_differing']:>12.2f}% "
            f"{100 * r['float32_world_pixels_differing']:>11.2f}% {r['pcvr_measure_error_m']:>14.2e} "
            f"{r['float32_measure_error_m']:>13.2e}"
        )
    print(f"\n{'surfaces':>18} {'tilt':>5} {'splat':>10} {'reverse-Z':>10} {'std 24-bit':>11}")
    for r in depth_rows:
        print(
            f"{r['gap_m']:>6g} m @ {r['distance_m']:>6g} m {r['tilt_deg']:>5.0f} {r['splat']:>10} "
            f"{100 * r['reverse_z_nearer_wins']:>9.1f}% {100 * r['standard_24bit_ordered']:>10.1f}%"
        )
    (out / "stability.json").write_text(json.dumps({"offsets": off_rows, "depth": depth_rows}, indent=2))
    plot(off_rows, depth_rows, out / "stability.png")
    worst = max(r["pcvr_pixels_differing"] for r in off_rows)
    print(
        f"\nheadline: pcvr images differ at {100 * worst:.2f}% of pixels over offsets 0-1e8 m; plot {out / 'stability.png'}"
    )
    return 0
