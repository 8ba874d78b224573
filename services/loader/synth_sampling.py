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
from services.loader.synth_layout import BLOCK_M, CLASS_FRACTIONS, LOT, STREET, Scene, z_order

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


#: the rows each feature draws from: a pick table's entries (rows in proportion to their weight)
#: or a table's rows themselves; and the columns of a row's position
DRAWS = {
    "building": ("s_pick", "s_o"),
    "crown": ("tree_pick", "trees"),
    "trunk": (None, "trees"),
    "bush": (None, "bushes"),
    "pole": (None, "poles"),
    "wire": (None, "wires"),
}


def _cum(w: np.ndarray) -> np.ndarray:
    """Cumulative shares of the weights on the last axis, exactly 1 from the last positive one on
    (a draw in [0, 1) then never lands on a choice of weight 0, rounding or not)."""
    total = w.sum(axis=-1, keepdims=True)
    cum = np.cumsum(np.divide(w, total, out=np.zeros_like(w), where=total > 0), axis=-1)
    last = w.shape[-1] - 1 - np.argmax((w > 0)[..., ::-1], axis=-1)
    cum[np.arange(w.shape[-1]) >= last[..., None]] = 1.0
    return cum


def _scan_tables(s: Scene, w: np.ndarray) -> tuple:
    """What the scan order draws from: the cumulative share of the points up to each Z-order cell,
    each cell's class shares, and each class's rows in each cell (the tables are in Z-order, so a
    cell's rows are one range). A cell gets each class's points in proportion to that class's
    weight in it (ground: its area outside footprints), so the town is the random order's."""
    levels = s.scan_levels
    cells = 1 << (2 * levels)
    shift = np.uint64(32 - 2 * levels)
    cell_of = lambda xy: (z_order(xy[:, 0], xy[:, 1], s.side) >> shift).astype(np.int64)  # noqa: E731
    share = np.zeros((cells, len(NEEDS)))
    ranges = np.zeros((len(NEEDS), cells, 2), np.int64)
    cell_m = s.side / (1 << levels)
    roofs = s.buildings
    centre = np.stack([(roofs[:, 0] + roofs[:, 2]) / 2, (roofs[:, 1] + roofs[:, 3]) / 2], 1)
    roof_area = np.bincount(cell_of(centre), (roofs[:, 2] - roofs[:, 0]) * (roofs[:, 3] - roofs[:, 1]), cells)
    share[:, 0] = np.maximum(cell_m * cell_m - roof_area, 0.0)
    for f, name in enumerate(NEEDS):
        if name not in DRAWS:
            continue
        pick, rows = DRAWS[name]
        if not len(getattr(s, rows)):
            continue
        xy = np.asarray(getattr(s, rows), np.float64)[:, :2]
        row_cell = cell_of(xy)
        entry_cell = row_cell if pick is None else row_cell[np.asarray(getattr(s, pick), np.int64)]
        bounds = np.searchsorted(entry_cell, np.arange(cells + 1))
        ranges[f, :, 0], ranges[f, :, 1] = bounds[:-1], bounds[1:]
        share[:, f] = bounds[1:] - bounds[:-1]
    mass = w * np.divide(share, share.sum(axis=0), out=np.zeros_like(share), where=share.sum(axis=0) > 0)
    return _cum(mass.sum(axis=1)), _cum(mass), ranges


def _tables(s: Scene) -> tuple:
    """The scene as the kernel's arguments (computed once per scene)."""
    cached = getattr(s, "_kernel_tables", None)
    if cached is not None:
        return cached
    w = np.array([CLASS_FRACTIONS[k] if need is None or len(getattr(s, need)) else 0.0 for k, need in NEEDS.items()])
    w = w / w.sum()
    cum = _cum(w)
    amp, kx, ky, ph = s.terrain
    f64 = lambda a, cols: np.ascontiguousarray(np.asarray(a, np.float64).reshape(-1, cols))
    tables = (
        cum,
        *_scan_tables(s, w),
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


def sample_records(
    s: Scene,
    seed: int,
    start: int,
    n: int,
    n_total: int,
    scan: bool,
    shift,
    scale: float,
    dtype: np.dtype,
    indices: np.ndarray | None = None,
) -> np.ndarray:
    """Points ``start .. start + n`` (or the ``n`` points numbered ``indices``) of the ``n_total``
    of the scene as LAS records of ``dtype``, quantized to ``scale`` after adding ``shift`` (scene
    coordinates are metres from the origin; the LAS grid starts at the header's offset); in scan
    order (see sample_points) or at random."""
    listed = np.empty(0, np.int64) if indices is None else np.ascontiguousarray(indices, np.int64)
    rec = np.zeros(n, dtype)
    out = rec.view(np.uint8).reshape(n, dtype.itemsize)
    args = (seed_key(seed), *_tables(s), np.asarray(shift, np.float64), 1.0 / float(scale), record_layout(dtype))
    parts = min(THREADS, max(n // MIN_PART, 1))
    cuts = [n * i // parts for i in range(parts + 1)]
    if parts == 1:
        sample_points(int(start), listed, int(n_total), bool(scan), int(s.scan_levels), *args, out)
    else:  # the kernel releases the GIL: both cores generate while a build routes the last chunk
        done = [
            _pool().submit(
                sample_points,
                int(start) + a,
                listed[a:b] if len(listed) else listed,
                int(n_total),
                bool(scan),
                int(s.scan_levels),
                *args,
                out[a:b],
            )
            for a, b in zip(cuts, cuts[1:])
        ]
        for f in done:
            f.result()
    if "gps_time" in dtype.names:
        # 200 kHz pulse rate: time follows the point index, so it is monotonic over the file
        rec["gps_time"] = 3.0e8 + ((start + np.arange(n)) if indices is None else listed) * 5e-6
    return rec
