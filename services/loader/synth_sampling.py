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


#: record fields the kernel writes, in the order of its ``layout`` offsets
LAYOUT_FIELDS = ("X", "Y", "Z", "intensity", "bit_fields", "classification", "scan_angle", "point_source_id")
LAYOUT_FIELDS += ("red", "green", "blue", "nir")


def record_layout(dtype: np.dtype) -> np.ndarray:
    """The kernel's ``layout`` for a laspy point format's record dtype."""
    legacy = "scan_angle_rank" in dtype.names  # formats 0-5
    aliases = {"classification": "raw_classification", "scan_angle": "scan_angle_rank"} if legacy else {}
    offsets = [dtype.fields[aliases.get(f, f)][1] if aliases.get(f, f) in dtype.names else -1 for f in LAYOUT_FIELDS]
    return np.array(offsets + [3 if legacy else 4, 0 if legacy else 1], np.int64)


THREADS = 2  # generating threads for a large range (points are independent: any split, same records)
MIN_PART = 1 << 16
_POOL: list = []


def _pool():
    if not _POOL:
        from concurrent.futures import ThreadPoolExecutor

        _POOL.append(ThreadPoolExecutor(max_workers=THREADS, thread_name_prefix="pcvr-synth"))
    return _POOL[0]


def sample_records(s: Scene, seed: int, start: int, n: int, shift, scale: float, dtype: np.dtype) -> np.ndarray:
    """Points ``start .. start + n`` of the scene as LAS records of ``dtype``, quantized to
    ``scale`` after adding ``shift`` (scene coordinates are metres from the origin; the LAS grid
    starts at the header's offset)."""
    rec = np.zeros(n, dtype)
    out = rec.view(np.uint8).reshape(n, dtype.itemsize)
    args = (seed_key(seed), *_tables(s), np.asarray(shift, np.float64), 1.0 / float(scale), record_layout(dtype))
    parts = min(THREADS, max(n // MIN_PART, 1))
    cuts = [n * i // parts for i in range(parts + 1)]
    if parts == 1:
        sample_points(int(start), *args, out)
    else:  # the kernel releases the GIL: both cores generate while a build routes the last chunk
        done = [_pool().submit(sample_points, int(start) + a, *args, out[a:b]) for a, b in zip(cuts, cuts[1:])]
        for f in done:
            f.result()
    if "gps_time" in dtype.names:
        # 200 kHz pulse rate: time follows the point index, so it is monotonic over the file
        rec["gps_time"] = 3.0e8 + (start + np.arange(n)) * 5e-6
    return rec
