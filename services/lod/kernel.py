"""The traversal: one numba kernel, a priority heap from the roots of every cloud at once.

Why one compiled kernel: per visited node the work is a dozen plane tests and a projected size;
in Python that is ~10 us a node, in numpy it only pays off over all nodes (100k nodes x 12
planes per frame is several ms). Compiled, only the visited frontier costs, ~0.1 us a node.

Rules, in the order the kernel applies them (Potree's ``updateVisibility`` with additions):

* A node is evaluated when its parent is selected (roots always). It is culled when its box
  lies behind a plane of *every* eye's frustum (see :mod:`services.lod.frustum`).
* Its priority is its projected diameter in pixels, the largest over the eyes:
  ``2 * radius * focal_px / distance`` (bounding sphere, view-space distance to the centre);
  ``inf`` when an eye is inside its box. Nodes below ``min_node_px`` are dropped (roots are
  exempt when ``keep_roots``: a far cloud stays a speck instead of vanishing, and a one-point
  cloud, of zero extent, can be drawn at all).
* With ``keep_roots`` the roots in view leave the heap first and are admitted while they fit the
  whole budget (no hysteresis band, no close): their points are the selection's *floor*
  (``C_PTS_FLOOR``), the fewest points that still draw every cloud in view, so any budget at or
  above the floor draws all of them (the dynamic budget never goes below it).
* Nodes leave the heap highest priority first (ties: lower global index) and are admitted while
  their points fit the budget. The first node that does not fit closes the selection to new
  nodes (Potree's ``break``: nothing of lower priority sneaks in).
* Hysteresis (only when last frame's selection is given), for nodes selected last frame: their
  heap key is priority x (1 + h), they stay above ``min_node_px x (1 - h)``, they are admitted
  while they fit the whole budget (also after the close), whereas new nodes must fit
  ``budget x (1 - h)``. A budget whose peak-to-peak wobble stays inside that band, or a pose
  that changes priorities by less than h, therefore changes nothing.
* With ``partial``, the first node that does not fit, if resident, is drawn in part: its first
  ``budget - points`` points (the budget's remainder), and its children are not evaluated. The
  selection then fills the budget to the point instead of to a node (~10k points, a third of a
  slow machine's frame), so the frame time follows the budget smoothly.
* An admitted node that is resident is drawn and its children are evaluated; one that is not is
  requested for loading, and its subtree is not entered (its children's points would be
  drawn without it: additive LoD).
* An *unavailable* node (its points do not read: the loader said so in ``nodes_unreadable``) is
  treated, while render does not hold it (a copy on the GPU from before the damage is drawn as
  any resident node), as a resident node with no points: admitted at a cost of 0 points (the
  same hysteresis and close), never requested, never in the draw list (render has nothing of it),
  and its children are evaluated as if it were drawn. Why this and not "never resident": a node
  that can never arrive would block its whole subtree for good (additive LoD waits for the
  parent), and the subtree is often in other, healthy files; drawing the children without the
  parent's points leaves that region sparser by exactly the lost points, which is all the damage
  there is. Why not skip it (treat it as culled): its priority still orders its children in the
  heap and its row carries their adaptive point size up to its drawn ancestors. It keeps a
  selection row (neither drawn nor requested, depth -1 like a requested row) for that reason.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# node states in Scene.state during one call
UNSEEN, CULLED, SMALL, OVER, LOAD, DRAW, UNAVAILABLE = 0, 1, 2, 3, 4, 5, 6
EPS_DIST = 1e-12

# counters
C_VISITED, C_CULLED, C_SMALL, C_OVER, C_SEL, C_DRAW, C_PTS_SEL, C_PTS_DRAW, C_NVIS, C_OVERFLOW, C_NEVICT = range(11)
C_PTS_FLOOR = 11  # points of the roots in view: what any budget must cover (the budget's floor)
C_UNAVAILABLE = 12  # unavailable nodes admitted (passed through to their children)
N_COUNTERS = 13


@njit(cache=True, nogil=True)
def _evaluate(g, c, center, half, radius, ref, planes, eye_rel, lin, scale, focal):
    """-1 when outside every eye's frustum, else the projected diameter in px (inf: eye inside)."""
    qx = center[g, 0] - ref[c, 0]
    qy = center[g, 1] - ref[c, 1]
    qz = center[g, 2] - ref[c, 2]
    hx, hy, hz = half[g, 0], half[g, 1], half[g, 2]
    n_eyes = planes.shape[1]
    visible = False
    for e in range(n_eyes):
        out = False
        for k in range(6):
            a = planes[c, e, k, 0]
            b = planes[c, e, k, 1]
            cc = planes[c, e, k, 2]
            s = a * qx + b * qy + cc * qz + planes[c, e, k, 3] + abs(a) * hx + abs(b) * hy + abs(cc) * hz
            if s < 0.0:
                out = True
                break
        if not out:
            visible = True
            break
    if not visible:
        return -1.0
    best = 0.0
    for e in range(n_eyes):
        dx = qx - eye_rel[c, e, 0]
        dy = qy - eye_rel[c, e, 1]
        dz = qz - eye_rel[c, e, 2]
        if abs(dx) <= hx and abs(dy) <= hy and abs(dz) <= hz:
            return np.inf
        vx = lin[c, e, 0, 0] * dx + lin[c, e, 0, 1] * dy + lin[c, e, 0, 2] * dz
        vy = lin[c, e, 1, 0] * dx + lin[c, e, 1, 1] * dy + lin[c, e, 1, 2] * dz
        vz = lin[c, e, 2, 0] * dx + lin[c, e, 2, 1] * dy + lin[c, e, 2, 2] * dz
        dist = math.sqrt(vx * vx + vy * vy + vz * vz)
        size = 2.0 * radius[g] * scale[c, e] * focal[e] / max(dist, EPS_DIST)
        if size > best:
            best = size
    return best


@njit(cache=True, nogil=True, inline="always")
def _better(pa, ia, pb, ib):
    return pa > pb or (pa == pb and ia < ib)


@njit(cache=True, nogil=True)
def _push(heap_p, heap_i, n, p, g):
    i = n
    while i > 0:
        par = (i - 1) >> 1
        if _better(p, g, heap_p[par], heap_i[par]):
            heap_p[i] = heap_p[par]
            heap_i[i] = heap_i[par]
            i = par
        else:
            break
    heap_p[i] = p
    heap_i[i] = g
    return n + 1


@njit(cache=True, nogil=True)
def _pop(heap_p, heap_i, n):
    """Remove the top; returns the new size (the top was read by the caller first)."""
    n -= 1
    p = heap_p[n]
    g = heap_i[n]
    i = 0
    while True:
        l = 2 * i + 1
        if l >= n:
            break
        r = l + 1
        m = l
        if r < n and _better(heap_p[r], heap_i[r], heap_p[l], heap_i[l]):
            m = r
        if _better(heap_p[m], heap_i[m], p, g):
            heap_p[i] = heap_p[m]
            heap_i[i] = heap_i[m]
            i = m
        else:
            break
    if n > 0:
        heap_p[i] = p
        heap_i[i] = g
    return n


@njit(cache=True, nogil=True)
def _box_distance(g, c, ox, oy, oz, e, center, half, ref, lin):
    """View-space distance from cloud-space offset (ox, oy, oz) (relative to ref) to g's box."""
    dx = max(abs(center[g, 0] - ref[c, 0] - ox) - half[g, 0], 0.0)
    dy = max(abs(center[g, 1] - ref[c, 1] - oy) - half[g, 1], 0.0)
    dz = max(abs(center[g, 2] - ref[c, 2] - oz) - half[g, 2], 0.0)
    vx = lin[c, e, 0, 0] * dx + lin[c, e, 0, 1] * dy + lin[c, e, 0, 2] * dz
    vy = lin[c, e, 1, 0] * dx + lin[c, e, 1, 1] * dy + lin[c, e, 1, 2] * dz
    vz = lin[c, e, 2, 0] * dx + lin[c, e, 2, 1] * dy + lin[c, e, 2, 2] * dz
    return math.sqrt(vx * vx + vy * vy + vz * vz)


@njit(cache=True, nogil=True)
def traverse(
    center,
    half,
    radius,
    spacing,
    child_lo,
    child_hi,
    parent,
    own,
    depth,
    cloud,
    roots,
    ref,
    planes,
    eye_rel,
    lin,
    scale,
    focal,
    budget,
    min_px,
    hyst,
    keep_roots,
    partial,
    resident,
    unavailable,
    prev,
    resident_idx,
    state,
    prio,
    pos,
    heap_p,
    heap_i,
    vis_idx,
    sel_idx,
    sel_prio,
    sel_draw,
    sel_base,
    sel_dist,
    sel_parent_pos,
    sel_depth,
    sel_count,
    evict_out,
    counters,
):
    """Run one selection. Outputs go to the sel_* arrays (admission order), evict_out and counters.

    Returns with counters[C_OVERFLOW] = 1 (and all scratch reset) when the output buffers are too
    small; the caller grows them and calls again.
    """
    for k in range(counters.shape[0]):
        counters[k] = 0
    n_eyes = planes.shape[1]
    cap_sel = sel_idx.shape[0]
    cap_vis = vis_idx.shape[0]
    budget_new = math.floor(budget * (1.0 - hyst))
    min_prev = min_px * (1.0 - hyst)
    nheap = 0
    nvis = 0
    nsel = 0
    points = 0
    points_drawn = 0
    closed = False
    overflow = False
    floor_points = 0
    partial_used = False
    n_unavailable = 0
    # with keep_roots the roots in view go first, in their priority order (ties: lower index)
    root_key = np.empty(roots.shape[0], np.float64)
    root_ids = np.empty(roots.shape[0], np.int64)
    n_root = 0

    for ri in range(roots.shape[0]):
        g = roots[ri]
        c = cloud[g]
        p = _evaluate(g, c, center, half, radius, ref, planes, eye_rel, lin, scale, focal)
        vis_idx[nvis] = g
        nvis += 1
        prio[g] = p
        if p < 0.0:
            state[g] = CULLED
            continue
        if not keep_roots and p < (min_prev if prev[g] else min_px):
            state[g] = SMALL
            continue
        key = p * (1.0 + hyst) if prev[g] else p
        if keep_roots:
            floor_points += 0 if unavailable[g] and not resident[g] else own[g]
            root_key[n_root] = -key
            root_ids[n_root] = g
            n_root += 1
        else:
            nheap = _push(heap_p, heap_i, nheap, key, g)
    root_order = np.argsort(root_key[:n_root], kind="mergesort")
    next_root = 0

    while nheap > 0 or next_root < n_root:
        if next_root < n_root:
            g = root_ids[root_order[next_root]]
            next_root += 1
        else:
            g = heap_i[0]
            nheap = _pop(heap_p, heap_i, nheap)
        c = cloud[g]
        n_pts = 0 if unavailable[g] and not resident[g] else own[g]
        if prev[g] or (keep_roots and parent[g] < 0):
            admit = points + n_pts <= budget
        else:
            admit = (not closed) and points + n_pts <= budget_new
        if not admit:
            room = (budget if (prev[g] or (keep_roots and parent[g] < 0)) else budget_new) - points
            if partial and not partial_used and not closed and resident[g] and room > 0:
                n_pts = room  # the first node that does not fit: drawn in part, its children not entered
                partial_used = True
                closed = True
            else:
                closed = True
                state[g] = OVER
                continue
        if nsel >= cap_sel or nvis + 2 > cap_vis:
            overflow = True
            break
        points += n_pts
        pos[g] = nsel
        sel_idx[nsel] = g
        sel_count[nsel] = n_pts
        sel_prio[nsel] = prio[g]
        par = parent[g]
        sel_parent_pos[nsel] = pos[par] if par >= 0 else -1
        if resident[g]:
            state[g] = DRAW
            sel_draw[nsel] = True
            sel_depth[nsel] = depth[g]
            points_drawn += n_pts
            # adaptive point size of this node alone: its spacing projected at its distance
            base = 0.0
            for e in range(n_eyes):
                dx = center[g, 0] - ref[c, 0] - eye_rel[c, e, 0]
                dy = center[g, 1] - ref[c, 1] - eye_rel[c, e, 1]
                dz = center[g, 2] - ref[c, 2] - eye_rel[c, e, 2]
                vx = lin[c, e, 0, 0] * dx + lin[c, e, 0, 1] * dy + lin[c, e, 0, 2] * dz
                vy = lin[c, e, 1, 0] * dx + lin[c, e, 1, 1] * dy + lin[c, e, 1, 2] * dz
                vz = lin[c, e, 2, 0] * dx + lin[c, e, 2, 1] * dy + lin[c, e, 2, 2] * dz
                dist = math.sqrt(vx * vx + vy * vy + vz * vz)
                b = spacing[g] * scale[c, e] * focal[e] / max(dist, EPS_DIST)
                if b > base:
                    base = b
                sel_dist[nsel, 1 + e] = _box_distance(
                    g, c, eye_rel[c, e, 0], eye_rel[c, e, 1], eye_rel[c, e, 2], e, center, half, ref, lin
                )
            sel_base[nsel] = base
            sel_dist[nsel, 0] = _box_distance(g, c, 0.0, 0.0, 0.0, 0, center, half, ref, lin)
            nsel += 1
            if n_pts < own[g]:  # drawn in part: its children are not entered
                continue
        elif unavailable[g]:
            state[g] = UNAVAILABLE
            sel_draw[nsel] = False
            sel_depth[nsel] = -1
            sel_base[nsel] = 0.0
            nsel += 1
            n_unavailable += 1
        else:
            state[g] = LOAD
            sel_draw[nsel] = False
            sel_depth[nsel] = -1
            sel_base[nsel] = 0.0
            nsel += 1
            continue
        for side in range(2):
            ch = child_lo[g] if side == 0 else child_hi[g]
            if ch < 0:
                continue
            p = _evaluate(ch, c, center, half, radius, ref, planes, eye_rel, lin, scale, focal)
            vis_idx[nvis] = ch
            nvis += 1
            prio[ch] = p
            if p < 0.0:
                state[ch] = CULLED
                continue
            if p < (min_prev if prev[ch] else min_px):
                state[ch] = SMALL
                continue
            nheap = _push(heap_p, heap_i, nheap, p * (1.0 + hyst) if prev[ch] else p, ch)

    # everything still in the heap was never admitted: over budget
    for k in range(nheap):
        state[heap_i[k]] = OVER
    for k in range(next_root, n_root):
        state[root_ids[root_order[k]]] = OVER

    n_evict = 0
    if not overflow:
        n_evict = _evict_order(resident_idx, state, prio, depth, evict_out)

    for k in range(nvis):
        g = vis_idx[k]
        s = state[g]
        if s == CULLED:
            counters[C_CULLED] += 1
        elif s == SMALL:
            counters[C_SMALL] += 1
        elif s == OVER:
            counters[C_OVER] += 1
        state[g] = UNSEEN
        prio[g] = -np.inf
        pos[g] = -1
    if partial_used:  # drawn in part: the budget left the rest of it out
        counters[C_OVER] += 1
    counters[C_VISITED] = nvis
    counters[C_SEL] = nsel
    counters[C_PTS_SEL] = points
    counters[C_PTS_DRAW] = points_drawn
    counters[C_NVIS] = nvis
    counters[C_OVERFLOW] = 1 if overflow else 0
    counters[C_NEVICT] = n_evict
    counters[C_PTS_FLOOR] = floor_points
    counters[C_UNAVAILABLE] = n_unavailable
    ndraw = 0
    for k in range(nsel):
        if sel_draw[k]:
            ndraw += 1
    counters[C_DRAW] = ndraw


@njit(cache=True, nogil=True)
def _evict_order(resident_idx, state, prio, depth, out):
    """Resident nodes not drawn, least wanted first: (priority, deeper first, index) ascending.

    Unreached and frustum-culled nodes (priority -inf) are the bulk: they are ordered by a
    counting sort on depth, O(resident); only the few evaluated-but-dropped nodes, which have a
    priority, are sorted. ``resident_idx`` is ascending, so equal keys stay in index order.
    """
    max_depth = 0
    n_cold = 0
    n_warm = 0
    for k in range(resident_idx.shape[0]):
        g = resident_idx[k]
        s = state[g]
        if s == DRAW:
            continue
        if depth[g] > max_depth:
            max_depth = depth[g]
        if s == UNSEEN or s == CULLED:
            n_cold += 1
        else:
            n_warm += 1
    if n_cold + n_warm == 0:
        return 0
    counts = np.zeros(max_depth + 2, np.int64)
    warm = np.empty(n_warm, np.int64)
    w = 0
    for k in range(resident_idx.shape[0]):
        g = resident_idx[k]
        s = state[g]
        if s == DRAW:
            continue
        if s == UNSEEN or s == CULLED:
            counts[max_depth - depth[g] + 1] += 1  # bucket 0 = deepest
        else:
            warm[w] = g
            w += 1
    for b in range(1, counts.shape[0]):
        counts[b] += counts[b - 1]
    for k in range(resident_idx.shape[0]):
        g = resident_idx[k]
        s = state[g]
        if s == UNSEEN or s == CULLED:
            b = max_depth - depth[g]
            out[counts[b]] = g
            counts[b] += 1
    if n_warm:
        negdepth = np.empty(n_warm)
        for k in range(n_warm):
            negdepth[k] = -depth[warm[k]]
        warm = warm[np.argsort(negdepth, kind="mergesort")]
        keys = np.empty(n_warm)
        for k in range(n_warm):
            keys[k] = prio[warm[k]]
        warm = warm[np.argsort(keys, kind="mergesort")]
        for k in range(n_warm):
            out[n_cold + k] = warm[k]
    return n_cold + n_warm
