"""Compiled additive-LoD sampling: one representative point per grid cell, bottom-up.

Every inner node takes a spatially uniform subset of its children's own points (grid cells sized
so about ``target`` cells are occupied, the point nearest each cell centre), and boxes are made
tight again afterwards because sampling moved points up the tree.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_OPTS = dict(nogil=True, cache=True, boundscheck=False)
#: a surface scanned from the air occupies more cells than its box's largest face would (terrain
#: relief, walls, crowns): first passes sized by the face occupied 1.6x the target's cells on a
#: synth town (0.3-2.7x), so the first cell is sqrt(1.6) larger, and most nodes take one pass
ROUGHNESS = 1.26


#: bits of a cell's index on each axis in its packed key (cells are at least 1/2^21 of the box)
AXIS_BITS = 21
_AXIS_MASK = (1 << AXIS_BITS) - 1
_FIB = np.uint64(0x9E3779B97F4A7C15)


@njit(**_OPTS)
def _grid_pick(x, y, z, cand, origin, cell, table, best, out, limit):
    """One point per occupied cubic cell of size ``cell``: the one nearest the cell centre.

    Returns how many cells were occupied and how many candidates were looked at: all of them,
    unless more than ``limit`` cells were occupied first (the pass is given up: the cell is too
    small, and its table, sized for ``limit``, would fill). ``out[:k]`` holds the picked
    candidate indices of a finished pass.

    ``table`` rows are a cell's packed key and its best distance's bits: a probe reads one
    16-byte row, and the table for a 20,000-point target fits in L2 (this is the build's
    largest kernel, and its probes are its cost).
    """
    size = table.shape[0]
    dist = table.view(np.float64)
    table[:, 0] = -1
    k = 0
    half = cell * 0.5
    inv = 1.0 / cell
    for t in range(cand.shape[0]):
        i = cand[t]
        px = x[i] - origin[0]
        py = y[i] - origin[1]
        pz = z[i] - origin[2]
        ix = np.int64(np.floor(px * inv))
        iy = np.int64(np.floor(py * inv))
        iz = np.int64(np.floor(pz * inv))
        dx = px - (ix * cell + half)
        dy = py - (iy * cell + half)
        dz = pz - (iz * cell + half)
        d = dx * dx + dy * dy + dz * dz
        key = ((ix & _AXIS_MASK) << (2 * AXIS_BITS)) | ((iy & _AXIS_MASK) << AXIS_BITS) | (iz & _AXIS_MASK)
        h = np.int64(((np.uint64(key) * _FIB) >> np.uint64(32)) * np.uint64(size) >> np.uint64(32))
        while True:
            occupant = table[h, 0]
            if occupant == -1:
                if k == limit:
                    return k + 1, t
                table[h, 0] = key
                dist[h, 1] = d
                best[h] = t
                out[k] = h
                k += 1
                break
            if occupant == key:
                if d < dist[h, 1]:
                    best[h] = t
                    dist[h, 1] = d
                break
            h += 1
            if h == size:
                h = 0
    for j in range(k):
        out[j] = best[out[j]]
    return k, cand.shape[0]


@njit(**_OPTS)
def _table(entries):
    """An open-addressing table for ``entries`` cells, at most two thirds full."""
    size = int(1.5 * entries) + 1
    return np.empty((size, 2), np.int64), np.empty(size, np.int64)


@njit(**_OPTS)
def grid_sample(x, y, z, cand, bmin, bmax, target):
    """Pick about ``target`` spatially uniform points among ``cand`` (indices into x, y, z).

    Cell size starts from the box's two largest extents (LiDAR is mostly surfaces, see
    :data:`ROUGHNESS`) and is refined
    from the occupied-cell count until it lands within [0.7, 1.4] x target. A pass that occupies
    more than 1.4 x target cells is given up as soon as it does, so the table is sized for the
    target, not for the candidates: a leaf pair's 40,000 candidates hashed into a table that
    stays in cache, where one sized for them did not (the kernel was the build's largest).
    Returns (picked candidate positions, cell size in grid units).
    """
    m = cand.shape[0]
    limit = min(int(1.4 * target), m)
    table, best = _table(limit + 1)
    out = np.empty(m, np.int64)
    ext = np.empty(3, np.float64)
    for a in range(3):
        ext[a] = max(float(bmax[a] - bmin[a]), 1.0)
    ext.sort()
    origin = np.empty(3, np.float64)
    for a in range(3):
        origin[a] = float(bmin[a])
    finest = max(ext[2] / _AXIS_MASK, 1.0)  # the quantization grid, or the packed key's
    cell = max(ROUGHNESS * np.sqrt(ext[1] * ext[2] / max(target, 1)), finest)
    k, seen = 0, m
    for _ in range(8):
        k, seen = _grid_pick(x, y, z, cand, origin, cell, table, best, out, limit)
        if 0.7 * target <= k <= 1.4 * target and seen == m:
            break
        if k < 0.7 * target and cell <= finest:
            break  # cannot go finer
        # a given-up pass saw ``k`` cells in ``seen`` candidates: the whole would occupy more
        ratio = k * (m / max(seen, 1)) / max(target, 1)
        cell = max(cell * np.sqrt(ratio) if k > 0 else cell * 0.5, finest)
    if seen < m:  # the last pass was given up: finish it, with a table for every candidate
        table, best = _table(m)
        k, seen = _grid_pick(x, y, z, cand, origin, cell, table, best, out, m)
    if k > 1.4 * target:  # still too many (thin line or cell floor): keep an even subset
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
def _gather(owner, lo, hi, a, b, out):
    """The positions in ``lo:hi`` that ``a`` or ``b`` own, into ``out`` as far as it goes;
    returns how many there are."""
    m = 0
    cap = out.shape[0]
    for i in range(lo, hi):
        o = owner[i]
        if o == a or o == b:
            if m < cap:
                out[m] = i
            m += 1
    return m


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
    leaf_max = 0
    for v in range(nodes):
        if clo[v] < 0:
            leaf_max = max(leaf_max, stop[v] - start[v])
            for i in range(start[v], stop[v]):
                owner[i] = v
    # a node's candidates are its two children's own points: two leaves', or two samples' (of
    # at most 1.4 x target each)
    held = np.empty(min(n, 2 * max(leaf_max, 2 * target)), np.int64)
    for v in range(nodes - 1, -1, -1):
        if clo[v] < 0:
            continue
        a, b = clo[v], chi[v]
        m = _gather(owner, start[v], stop[v], a, b, held)
        if m > held.shape[0]:  # never, by the bound above (the kernels write unchecked)
            held = np.empty(m, np.int64)
            _gather(owner, start[v], stop[v], a, b, held)
        if m < 2:
            continue
        cand = held[:m]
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
            box[v, 0] = min(box[v, 0], x[i])
            box[v, 3] = max(box[v, 3], x[i])
            box[v, 1] = min(box[v, 1], y[i])
            box[v, 4] = max(box[v, 4], y[i])
            box[v, 2] = min(box[v, 2], z[i])
            box[v, 5] = max(box[v, 5], z[i])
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
