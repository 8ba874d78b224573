"""The build's kernels on their own: the median split and the grid sample, at their edges.

The sampled pivot (partition.PIVOT_SAMPLE), the given-up grid pass (sampling._grid_pick) and
routing by the last bucket's open box (partition.assign_buckets) are shortcuts that must never
change what the kernels guarantee: the k-th key in place with the
others on their sides, whatever the keys (ties, sorted runs, a few distinct values), and about
``target`` points one per cell, or an even subset where the cells cannot get there.
"""

from __future__ import annotations

import numpy as np
import pytest

from services.loader.build.assemble import TopTree
from services.loader.build.partition import PIVOT_SAMPLE, _select, assign_buckets
from services.loader.build.sampling import grid_sample

N = 40 * PIVOT_SAMPLE  # large enough that every range of the first passes takes a sampled pivot
RNG = np.random.default_rng(7)
KEYS = {
    "uniform": RNG.integers(-(2**31), 2**31 - 1, N),
    "sorted": np.arange(N),
    "reversed": np.arange(N)[::-1].copy(),
    "all equal": np.full(N, 5),
    "three values": RNG.integers(0, 3, N),
    "sorted runs": np.concatenate([np.arange(N // 4)] * 4),
}


@pytest.mark.parametrize("case", KEYS)
@pytest.mark.parametrize("where", [0.0, 0.001, 0.3, 0.5, 0.97, 1.0])
def test_select_puts_the_kth_key_in_place_and_keeps_the_rows_together(case, where):
    key = KEYS[case].astype(np.int32)
    x, y, z = key.copy(), (key * 3).astype(np.int32), (key - 1).astype(np.int32)
    p = np.arange(N, dtype=np.int64)
    k = min(int(where * N), N - 1)
    _select(x, x, y, z, p, 0, N, k)
    assert x[:k].max(initial=x[k]) <= x[k] <= x[k + 1 :].min(initial=x[k])
    assert np.array_equal(x, key[p]) and np.array_equal(y, key[p] * 3) and np.array_equal(z, key[p] - 1)
    assert np.array_equal(np.sort(p), np.arange(N))  # a permutation: nothing lost or doubled


def _sample(x, y, z, target):
    cand = np.arange(len(x), dtype=np.int64)
    box = [int(v.min()) for v in (x, y, z)] + [int(v.max()) for v in (x, y, z)]
    return grid_sample(x, y, z, cand, np.array(box[:3]), np.array(box[3:]), target)


@pytest.mark.parametrize("shape", ["surface", "volume", "line", "duplicates"])
def test_grid_sample_lands_near_its_target_one_point_a_cell(shape):
    n, target = 60_000, 2_000
    r = np.random.default_rng(3)
    if shape == "surface":  # a rough roof: the first pass is sized by the box's largest face
        x, y = r.integers(0, 100_000, n), r.integers(0, 100_000, n)
        z = (2_000 * np.sin(x / 9_000.0) + r.integers(0, 300, n)).astype(np.int64)
    elif shape == "volume":  # far more cells than a face predicts: early passes are given up
        x, y, z = (r.integers(0, 100_000, n) for _ in range(3))
    elif shape == "line":
        x = r.integers(0, 1_000_000, n)
        y = z = np.zeros(n, np.int64)
    else:  # fewer distinct positions than the target: an even top-up of the rest
        x = y = z = r.integers(0, 500, n)
    x, y, z = (np.ascontiguousarray(v, np.int32) for v in (x, y, z))
    picked, cell = _sample(x, y, z, target)
    assert len(np.unique(picked)) == len(picked) and 0 <= picked.min() and picked.max() < n
    if shape in ("surface", "volume"):  # one point in each occupied cell (topped up to the target)
        at = np.stack([x[picked], y[picked], z[picked]], 1) - np.array([x.min(), y.min(), z.min()])
        cells = len({tuple(c) for c in np.floor(at / cell).astype(np.int64)})
        assert 0.7 * target <= cells <= 1.4 * target and max(cells, target) == len(picked)
    else:
        assert len(picked) == target


def test_grid_sample_over_the_whole_32_bit_grid_keeps_every_cell_apart():
    """Two dense patches at the two ends of the int32 grid on one axis: a cell's packed key holds
    2^21 cells an axis, so the cell is never finer than the box / 2^21 (a finer one would give
    cells of both patches one key), and each patch keeps its share of the sample."""
    n, target = 40_000, 2_000
    r = np.random.default_rng(5)
    far = r.random(n) < 0.5
    x = np.where(far, 2**31 - 5_000, 0) + r.integers(0, 4_000, n)
    y, z = r.integers(0, 4_000, n), r.integers(0, 50, n)
    x, y, z = (np.ascontiguousarray(v, np.int32) for v in (x, y, z))
    picked, cell = _sample(x, y, z, target)
    assert cell >= (int(x.max()) - int(x.min())) / (2**21 - 1) and len(picked) == target
    assert len(np.unique(picked)) == len(picked)
    assert 0.3 < far[picked].mean() < 0.7, "both patches keep their share"


@pytest.mark.parametrize("order", ["scan", "random"])
def test_routing_by_the_last_bucket_s_open_box_is_the_walk_s_routing(order):
    """Points on split planes included (a coarse grid puts thousands on them): they must still be
    spread by their index, never sent after the previous point."""
    r = np.random.default_rng(11)
    pts = r.integers(0, 64, (200_000, 3)).astype(np.int32)
    if order == "scan":  # strip by strip, as a survey delivers them
        pts = pts[np.lexsort((pts[:, 1], pts[:, 0] // 8))]
    routing = TopTree.from_sample(pts[::50], 64).routing()
    x, y, z = (np.ascontiguousarray(pts[:, a]) for a in range(3))
    got = routing.assign(x, y, z, 1000)
    walked = np.empty(len(x), np.int32)
    never = np.zeros_like(routing.inside)
    never[:, :3] = 2**62  # no point is inside an empty box: every point walks
    assign_buckets(
        x, y, z, 1000, routing.axis, routing.split, routing.child_lo, routing.child_hi, routing.bucket, never, walked
    )
    assert routing.buckets > 8 and np.array_equal(got, walked)
    records = np.zeros(len(x), np.dtype([("X", "<i4"), ("Y", "<i4"), ("Z", "<i4"), ("intensity", "<u2")]))
    records["X"], records["Y"], records["Z"] = x, y, z
    assert np.array_equal(routing.assign(records["X"], records["Y"], records["Z"], 1000), got), "as a block routes"
    on_plane = np.isin(x, routing.split[routing.axis == 0])
    assert on_plane.sum() > 1000 and len(np.unique(got[on_plane])) > 1
