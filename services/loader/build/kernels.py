"""Compiled kernels of the kd-tree build: in-place median partitioning and grid sampling.

Why numba: a median split with numpy fancy indexing copies every column at every level (about
0.5M points/s); partitioning the three coordinate arrays and a permutation in place, with
quickselect, is O(n) per level without copies, and ``nogil`` lets two subtrees build at once on
two cores in one process (one process = one copy of the interpreter in RSS).

All coordinates here are the quantized int32 grid of the input (exact, no float rounding).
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


@njit(**_OPTS)
def _select(key, x, y, z, p, lo, hi, k):
    """Quickselect: afterwards key[lo:k] <= key[k] <= key[k+1:hi] (arrays permuted together)."""
    hi = hi - 1
    while hi > lo:
        mid = (lo + hi) >> 1
        # median of three as pivot, moved to lo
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
            if xi < mnx: mnx = xi
            if xi > mxx: mxx = xi
            if yi < mny: mny = yi
            if yi > mxy: mxy = yi
            if zi < mnz: mnz = zi
            if zi > mxz: mxz = zi
        box[v, 0] = mnx; box[v, 1] = mny; box[v, 2] = mnz
        box[v, 3] = mxx; box[v, 4] = mxy; box[v, 5] = mxz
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
    return (start[:count], stop[:count], parent[:count], clo[:count], chi[:count], depth[:count],
            axis[:count], split[:count], box[:count])


@njit(**_OPTS)
def _grid_pick(x, y, z, cand, origin, cell, table_keys, table_best, table_dist, out):
    """One point per occupied cubic cell of size ``cell``: the one nearest the cell centre.

    Returns how many cells were occupied; ``out[:k]`` holds the picked candidate indices.
    """
    mask = table_keys.shape[0] - 1
    table_keys[:, 0] = -1
    k = 0
    half = cell * 0.5
    for t in range(cand.shape[0]):
        i = cand[t]
        fx = (x[i] - origin[0]) / cell
        fy = (y[i] - origin[1]) / cell
        fz = (z[i] - origin[2]) / cell
        ix = np.int64(np.floor(fx))
        iy = np.int64(np.floor(fy))
        iz = np.int64(np.floor(fz))
        dx = (x[i] - origin[0]) - (ix * cell + half)
        dy = (y[i] - origin[1]) - (iy * cell + half)
        dz = (z[i] - origin[2]) - (iz * cell + half)
        d = dx * dx + dy * dy + dz * dz
        h = ((ix * 73856093) ^ (iy * 19349663) ^ (iz * 83492791)) & mask
        while True:
            if table_keys[h, 0] == -1:
                table_keys[h, 0] = ix
                table_keys[h, 1] = iy
                table_keys[h, 2] = iz
                table_best[h] = t
                table_dist[h] = d
                out[k] = h
                k += 1
                break
            if table_keys[h, 0] == ix and table_keys[h, 1] == iy and table_keys[h, 2] == iz:
                if d < table_dist[h]:
                    table_best[h] = t
                    table_dist[h] = d
                break
            h = (h + 1) & mask
    for j in range(k):
        out[j] = table_best[out[j]]
    return k


@njit(**_OPTS)
def grid_sample(x, y, z, cand, bmin, bmax, target):
    """Pick about ``target`` spatially uniform points among ``cand`` (indices into x, y, z).

    Cell size starts from the box's two largest extents (LiDAR is mostly surfaces) and is refined
    from the occupied-cell count until it lands within [0.7, 1.4] x target. Returns (picked
    candidate positions, cell size in grid units).
    """
    m = cand.shape[0]
    size = 1
    while size < 2 * m:
        size <<= 1
    keys = np.empty((size, 3), np.int64)
    best = np.empty(size, np.int64)
    dist = np.empty(size, np.float64)
    out = np.empty(m, np.int64)
    ext = np.empty(3, np.float64)
    for a in range(3):
        ext[a] = max(float(bmax[a] - bmin[a]), 1.0)
    ext.sort()
    origin = np.empty(3, np.float64)
    for a in range(3):
        origin[a] = float(bmin[a])
    cell = max(np.sqrt(ext[1] * ext[2] / max(target, 1)), 1.0)
    k = 0
    for _ in range(8):
        k = _grid_pick(x, y, z, cand, origin, cell, keys, best, dist, out)
        if 0.7 * target <= k <= 1.4 * target:
            break
        if k < 0.7 * target and cell <= 1.0:
            break  # the quantization grid itself: cannot go finer
        ratio = k / max(target, 1)
        cell = max(cell * np.sqrt(ratio) if k > 0 else cell * 0.5, 1.0)
    if k > 1.4 * target:   # still too many (thin line or cell floor): keep an even subset
        step = k / target
        sel = np.empty(int(target), np.int64)
        for j in range(sel.shape[0]):
            sel[j] = out[int(j * step)]
        return sel, cell
    if k < target and m > k:
        # duplicates below the grid's resolution: any of them represents the cell, so top up
        # with an even stride over the unpicked candidates
        taken = np.zeros(m, np.bool_)
        for j in range(k):
            taken[out[j]] = True
        free = m - k
        extra = min(int(target) - k, free)
        step = free / extra
        nxt = 0.0
        seen = 0
        for t in range(m):
            if taken[t]:
                continue
            if seen >= int(nxt) and k < target:
                out[k] = t
                k += 1
                nxt += step
            seen += 1
    return out[:k].copy(), cell


@njit(**_OPTS)
def keep_one(picked, cand, owner, a, b):
    """Un-pick one point of a child the pick would empty (marks it -1): no inner node is empty."""
    for child in (a, b):
        had = 0
        taken = 0
        last = -1
        for t in range(cand.shape[0]):
            if owner[cand[t]] == child:
                had += 1
        for t in range(picked.shape[0]):
            if picked[t] >= 0 and owner[cand[picked[t]]] == child:
                taken += 1
                last = t
        if had > 0 and taken == had:
            picked[last] = -1


@njit(**_OPTS)
def sample_bottom_up(x, y, z, start, stop, clo, chi, box, target):
    """Additive LoD: every inner node takes a uniform subset of its children's own points.

    ``owner[i]`` starts as the leaf holding position i; nodes are visited children-first (reverse
    creation order), each taking at most min(target, candidates // 2) so no child is emptied.
    Returns owner and each node's sampling cell size (0 for leaves).
    """
    n = x.shape[0]
    nodes = start.shape[0]
    owner = np.empty(n, np.int32)
    cells = np.zeros(nodes, np.float64)
    for v in range(nodes):
        if clo[v] < 0:
            for i in range(start[v], stop[v]):
                owner[i] = v
    for v in range(nodes - 1, -1, -1):
        if clo[v] < 0:
            continue
        a, b = clo[v], chi[v]
        m = 0
        for i in range(start[v], stop[v]):
            if owner[i] == a or owner[i] == b:
                m += 1
        if m < 2:
            continue
        cand = np.empty(m, np.int64)
        m = 0
        for i in range(start[v], stop[v]):
            if owner[i] == a or owner[i] == b:
                cand[m] = i
                m += 1
        want = min(target, m // 2)
        if want < 1:
            continue
        picked, cell = grid_sample(x, y, z, cand, box[v, :3], box[v, 3:], want)
        keep_one(picked, cand, owner, a, b)
        for t in range(picked.shape[0]):
            if picked[t] >= 0:
                owner[cand[picked[t]]] = v
        cells[v] = cell
    return owner, cells


@njit(**_OPTS)
def assign_buckets(x, y, z, index_base, t_axis, t_split, t_lo, t_hi, t_bucket, out):
    """Route each point down the top tree's split planes to its bucket.

    Points exactly on a plane go to either side by a different bit of their input index at every
    level, so a million equal points still spread over every bucket (the same bit at every level
    would send all ties down just two paths, and blow the memory limit).
    """
    for i in range(x.shape[0]):
        v = 0
        level = 0
        while t_axis[v] >= 0:
            a = t_axis[v]
            c = x[i] if a == 0 else (y[i] if a == 1 else z[i])
            s = t_split[v]
            if c < s or (c == s and (((index_base + i) >> (level % 62)) & 1) == 0):
                v = t_lo[v]
            else:
                v = t_hi[v]
            level += 1
        out[i] = t_bucket[v]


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


@njit(**_OPTS)
def tight_boxes(x, y, z, first, clo, chi):
    """Boxes tight over each subtree's points *after* sampling moved points up to ancestors.

    ``x[first[v]:first[v + 1]]`` are node v's own points; children have larger ids than parents.
    A node whose subtree is empty keeps an inverted box (min > max).
    """
    n = first.shape[0] - 1
    box = np.empty((n, 6), np.int64)
    for v in range(n):
        box[v, 0] = box[v, 1] = box[v, 2] = np.int64(2**62)
        box[v, 3] = box[v, 4] = box[v, 5] = -np.int64(2**62)
        for i in range(first[v], first[v + 1]):
            box[v, 0] = min(box[v, 0], x[i]); box[v, 3] = max(box[v, 3], x[i])
            box[v, 1] = min(box[v, 1], y[i]); box[v, 4] = max(box[v, 4], y[i])
            box[v, 2] = min(box[v, 2], z[i]); box[v, 5] = max(box[v, 5], z[i])
    for v in range(n - 1, -1, -1):
        for c in (clo[v], chi[v]):
            if c >= 0:
                for a in range(3):
                    box[v, a] = min(box[v, a], box[c, a])
                    box[v, 3 + a] = max(box[v, 3 + a], box[c, 3 + a])
    return box


def own_box(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
    """(6,) int64 box of a few points; inverted when there are none (a neutral element for union)."""
    if len(x) == 0:
        big = 2**62
        return np.array([big, big, big, -big, -big, -big], np.int64)
    return np.array([x.min(), y.min(), z.min(), x.max(), y.max(), z.max()], np.int64)


def warm_up() -> None:
    """Compile (or load from cache) every kernel on a tiny input."""
    x = np.array([0, 3, 1, 2], np.int32)
    r = kd_build(x.copy(), x.copy(), x.copy(), np.arange(4, dtype=np.int64), 2)
    sample_bottom_up(x, x, x, r[0], r[1], r[3], r[4], r[8], 1)
    out = np.empty(4, np.int32)
    assign_buckets(x, x, x, 0, np.array([-1], np.int8), np.zeros(1, np.int64), np.array([-1], np.int32),
                   np.array([-1], np.int32), np.zeros(1, np.int32), out)
    counting_sort(out, 1)
    tight_boxes(x, x, x, np.array([0, 2, 3, 4], np.int64), r[3], r[4])
    # the signatures the top of the tree calls from Python (services.loader.build.assemble)
    box = np.array([[0, 0, 0, 3, 3, 3]], np.int64)
    picked, _ = grid_sample(x, x, x, np.arange(4, dtype=np.int64), box[0, :3], box[0, 3:], 2)
    keep_one(picked, np.arange(4, dtype=np.int64), np.array([0, 0, 1, 1], np.int32), 0, 1)
