"""The points of a `pcvr synth` town: any range of point indices, as LAS-ready columns.

Why per feature: each kind of surface is scanned differently (ground under roofs is never hit,
crowns give several returns, wires sag), so each point first draws its feature by
:data:`~services.loader.synth_layout.CLASS_FRACTIONS`, then its position, class, colour,
intensity and return counts from that feature's sampler, plus the survey columns (strip, scan
angle, nir) every LAS reader expects. The sampling itself is compiled
(:mod:`services.loader.synth_kernel`): point ``i`` depends on the seed and ``i`` alone.
"""

from __future__ import annotations

import numpy as np

from services.loader.synth_kernel import sample_points, seed_key
from services.loader.synth_layout import BLOCK_M, CLASS_FRACTIONS, LOT, STREET, Scene

#: the scene's tables a feature needs: one whose table is empty (a scene too small for a park,
#: say) gets no points, and the others share its fraction
NEEDS = {
    "ground": None,
    "building": "s_pick",
    "crown": "trees",
    "trunk": "trees",
    "bush": "bushes",
    "pole": "poles",
    "wire": "wires",
}


def _tables(s: Scene) -> tuple:
    """The scene as the kernel's arguments (computed once per scene)."""
    cached = getattr(s, "_kernel_tables", None)
    if cached is not None:
        return cached
    w = np.array([CLASS_FRACTIONS[k] if need is None or len(getattr(s, need)) else 0.0 for k, need in NEEDS.items()])
    cum = np.cumsum(w / w.sum())
    cum[-1] = 1.0
    amp, kx, ky, ph = s.terrain
    f64 = lambda a, cols: np.ascontiguousarray(np.asarray(a, np.float64).reshape(-1, cols))
    tables = (
        cum,
        float(s.side),
        BLOCK_M,
        STREET,
        LOT,
        int(s.nlots),
        np.ascontiguousarray(np.stack([amp, kx, ky, ph]).astype(np.float64)),
        np.ascontiguousarray(np.stack([s.rect_x0, s.rect_y0, s.rect_x1, s.rect_y1]).astype(np.float64)),
        np.ascontiguousarray(s.s_pick, np.int64),
        f64(s.s_table, 10),
        np.ascontiguousarray(s.s_rgb, np.uint8).reshape(-1, 3),
        np.ascontiguousarray(s.s_inten, np.float64),
        np.ascontiguousarray(s.tree_pick, np.int64),
        f64(s.trees, 5),
        np.ascontiguousarray(s.tree_rgb, np.uint8).reshape(-1, 3),
        f64(s.bushes, 4),
        f64(s.poles, 4),
        f64(s.wires, 6),
    )
    s._kernel_tables = tables
    return tables


def sample_range(s: Scene, seed: int, start: int, n: int, shift: np.ndarray, scale: float) -> dict:
    """Points ``start .. start + n`` of the scene, quantized to ``scale`` after adding ``shift``
    (scene coordinates are metres from the origin; the LAS grid starts at the header's offset)."""
    xyz = np.empty((n, 3), np.int32)
    u16 = np.empty((n, 6), np.uint16)
    u8 = np.empty((n, 3), np.uint8)
    scan = np.empty(n, np.float64)
    sample_points(
        int(start),
        seed_key(seed),
        *_tables(s),
        np.asarray(shift, np.float64),
        1.0 / float(scale),
        xyz,
        u16,
        u8,
        scan,
    )
    names16 = ("intensity", "red", "green", "blue", "nir", "strip")
    out = {"X": xyz[:, 0], "Y": xyz[:, 1], "Z": xyz[:, 2], "scan_angle": scan}
    out.update({k: u16[:, i] for i, k in enumerate(names16)})
    out.update({k: u8[:, i] for i, k in enumerate(("classification", "return_number", "number_of_returns"))})
    return out
