"""Compiled median partitioning: the balanced kd-tree's splits, bucket routing, counting sorts.

Why numba: a median split with numpy fancy indexing copies every column at every level (about
0.5M points/s); partitioning the three coordinate arrays and a permutation in place, with
quickselect, is O(n) per level without copies, and ``nogil`` lets two subtrees build at once on
two cores in one process (one process = one copy of the interpreter in RSS). All coordinates are
the quantized int32 grid of the input (exact, no float rounding).
"""

from __future__ import annotations

import numpy as np
from numba import njit

_OPTS = dict(nogil=True, cache=True, boundscheck=False)


@njit(**_OPTS)
def _swap(x, y, z, p, i, j):
    x[i], x[j] = x[j], x[i]
    y[i], y[j] = y[j], y[i]
    z[i], z[j] = z[j], z[i]
    p[i], p[j] = p[j], p[i]


PIVOT_SAMPLE = 512  # keys sampled to place a pivot beside the k-th (rank error ~2 % of a range)
PIVOT_SLACK = 48  # sampled keys between that pivot and the k-th's estimate: ~4 standard errors


@njit(**_OPTS)
def _place_pivot(key, x, y, z, p, lo, hi, k):
    """Move to ``lo`` a pivot just beyond the k-th key, on the side of the range's shorter part.

    Why: median-of-three quickselect looks at ~3 n keys, half of them on the wrong side of a
    branch (the build's largest kernel). A pivot estimated from a sorted sample of the keys
    leaves the k-th in the shorter part, and the next pivot, placed the same way, leaves it in
    a sliver: about 1.5 n keys in all. A poor estimate costs passes, never the result.
    """
    n = hi - lo + 1
    sample = np.empty(PIVOT_SAMPLE, np.int64)
    for j in range(PIVOT_SAMPLE):
        sample[j] = key[lo + (j * n) // PIVOT_SAMPLE]
    order = np.argsort(sample)
    r = ((k - lo) * PIVOT_SAMPLE) // n
    r = min(r + PIVOT_SLACK, PIVOT_SAMPLE - 1) if 2 * (k - lo) < n else max(r - PIVOT_SLACK, 0)
    _swap(x, y, z, p, lo, lo + (order[r] * n) // PIVOT_SAMPLE)


@njit(**_OPTS)
def _select(key, x, y, z, p, lo, hi, k):
    """Quickselect: afterwards key[lo:k] <= key[k] <= key[k+1:hi] (arrays permuted together)."""
    hi = hi - 1
    while hi > lo:
        mid = (lo + hi) >> 1
        if hi - lo > 8 * PIVOT_SAMPLE:
            _place_pivot(key, x, y, z, p, lo, hi, k)
        else:  # median of three as pivot, moved to lo
            a, b, c = key[lo], key[mid], key[hi]
            if (a <= b <= c) or (c <= b <= a):
                _swap(x, y, z, p, lo, mid)
            elif (b <= c <= a) or (a <= c <= b):
                _swap(x, y, z, p, lo, hi)
        pivot = key[lo]
        i = lo + 1
        j = hi
        while True:  # Hoare partition: equal keys go to both sides, so all-equal input stays O(n)
            while i <= j and key[i] < pivot:
                i += 1
            while i <= j and key[j] > pivot:
                j -= 1
            if i >= j:
                break
            _swap(x, y, z, p, i, j)
            i += 1
            j -= 1
        _swap(x, y, z, p, lo, j)
        if j == k:
            return
        if j < k:
            lo = j + 1
        else:
            hi = j - 1


@njit(**_OPTS)
def kd_build(x, y, z, perm, leaf_size):
    """Median-split kd-tree over all points, in place; leaves hold at most ``leaf_size`` points.

    Returns per node: start, stop (range in the permuted arrays), parent, child_lo, child_hi,
    depth, split axis, split value, and the tight int bbox (6 columns).
    """
    n = x.shape[0]
    cap = 4 * (n // max(leaf_size, 1) + 2)
    start = np.empty(cap, np.int64)
    stop = np.empty(cap, np.int64)
    parent = np.full(cap, -1, np.int32)
    clo = np.full(cap, -1, np.int32)
    chi = np.full(cap, -1, np.int32)
    depth = np.zeros(cap, np.int16)
    axis = np.full(cap, -1, np.int8)
    split = np.zeros(cap, np.int64)
    box = np.zeros((cap, 6), np.int64)
    stack = np.empty(cap, np.int32)
    start[0] = 0
    stop[0] = n
    count = 1
    top = 0
    stack[0] = 0
    top = 1
    while top > 0:
        top -= 1
        v = stack[top]
        lo = start[v]
        hi = stop[v]
        mnx = mny = mnz = np.int64(2**62)
        mxx = mxy = mxz = -np.int64(2**62)
        for i in range(lo, hi):
            xi, yi, zi = x[i], y[i], z[i]
            if xi < mnx:
                mnx = xi
            if xi > mxx:
                mxx = xi
            if yi < mny:
                mny = yi
            if yi > mxy:
                mxy = yi
            if zi < mnz:
                mnz = zi
            if zi > mxz:
                mxz = zi
        box[v, 0] = mnx
        box[v, 1] = mny
        box[v, 2] = mnz
        box[v, 3] = mxx
        box[v, 4] = mxy
        box[v, 5] = mxz
        if hi - lo <= leaf_size:
            continue
        ex, ey, ez = mxx - mnx, mxy - mny, mxz - mnz
        ax = 0
        if ey > ex and ey >= ez:
            ax = 1
        elif ez > ex and ez > ey:
            ax = 2
        mid = (lo + hi) >> 1
        if ax == 0:
            _select(x, x, y, z, perm, lo, hi, mid)
            split[v] = x[mid]
        elif ax == 1:
            _select(y, x, y, z, perm, lo, hi, mid)
            split[v] = y[mid]
        else:
            _select(z, x, y, z, perm, lo, hi, mid)
            split[v] = z[mid]
        axis[v] = ax
        for side in range(2):
            c = count
            count += 1
            start[c] = lo if side == 0 else mid
            stop[c] = mid if side == 0 else hi
            parent[c] = v
            depth[c] = depth[v] + 1
            if side == 0:
                clo[v] = c
            else:
                chi[v] = c
            stack[top] = c
            top += 1
    return (
        start[:count],
        stop[:count],
        parent[:count],
        clo[:count],
        chi[:count],
        depth[:count],
        axis[:count],
        split[:count],
        box[:count],
    )


@njit(**_OPTS)
def assign_buckets(x, y, z, index_base, t_axis, t_split, t_lo, t_hi, t_bucket, t_inside, out):
    """Route each point down the top tree's split planes to its bucket.

    Points exactly on a plane go to either side by a different bit of their input index at every
    level, so a million equal points still spread over every bucket (the same bit at every level
    would send all ties down just two paths, and blow the memory limit).

    A point strictly inside the open box of the previous point's leaf (``t_inside``: no plane on
    the way there touches it) goes where the walk would send it, without the walk: a survey's
    points come strip by strip, so most of them follow one of their own bucket.
    """
    last = -1
    for i in range(x.shape[0]):
        xi, yi, zi = np.int64(x[i]), np.int64(y[i]), np.int64(z[i])
        if (
            last >= 0
            and t_inside[last, 0] < xi < t_inside[last, 3]
            and t_inside[last, 1] < yi < t_inside[last, 4]
            and t_inside[last, 2] < zi < t_inside[last, 5]
        ):
            out[i] = t_bucket[last]
            continue
        idx = index_base + i
        v = 0
        level = 0
        a = t_axis[v]
        while a >= 0:  # the side as a value, not a branch: a plane splits random points 50:50
            c = xi if a == 0 else (yi if a == 1 else zi)
            s = t_split[v]
            up = (c > s) | ((c == s) & (((idx >> (level % 62)) & 1) == 1))
            v = t_hi[v] if up else t_lo[v]
            a = t_axis[v]
            level += 1
        out[i] = t_bucket[v]
        last = v


def open_boxes(axis: np.ndarray, split: np.ndarray, child_lo: np.ndarray, child_hi: np.ndarray) -> np.ndarray:
    """(nodes, 6) int64: each node's region, bounded by the split planes above it (min x, y, z,
    max x, y, z; a plane bounds both sides, so the open box holds no point on a plane)."""
    big = np.int64(2**62)
    box = np.empty((len(axis), 6), np.int64)
    box[0, :3], box[0, 3:] = -big, big
    for v in range(len(axis)):  # children have larger ids than their parent
        a = int(axis[v])
        if a < 0:
            continue
        lo, hi = int(child_lo[v]), int(child_hi[v])
        box[lo] = box[hi] = box[v]
        box[lo, 3 + a] = min(box[v, 3 + a], split[v])
        box[hi, a] = max(box[v, a], split[v])
    return box


@njit(**_OPTS)
def counting_sort(keys, nkeys):
    """Stable counting sort by small integer keys (bucket of a point, node owning a position).

    Returns (order, first) with ``order[first[k]:first[k + 1]]`` the indices whose key is k.
    """
    first = np.zeros(nkeys + 1, np.int64)
    for i in range(keys.shape[0]):
        first[keys[i] + 1] += 1
    for k in range(nkeys):
        first[k + 1] += first[k]
    fill = first[:-1].copy()
    order = np.empty(keys.shape[0], np.int64)
    for i in range(keys.shape[0]):
        k = keys[i]
        order[fill[k]] = i
        fill[k] += 1
    return order, first
