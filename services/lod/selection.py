"""``select(request) -> Selection``: the LoD service's pure core, one call per frame.

Pure in the sense that matters: the result depends only on the request (the memoised scene
arrays and scratch buffers are invisible; a second call with the same request returns the same
selection). The steps: scene arrays for the clouds (memoised), per-frame camera arrays, resident
and last-frame masks, the compiled traversal, adaptive sizes, front-to-back orders.
"""

from __future__ import annotations

from collections.abc import Hashable
from time import perf_counter

import numpy as np

from services.lod import kernel as K
from services.lod.frustum import frame_params
from services.lod.order import front_to_back
from services.lod.point_size import point_sizes
from services.lod.scene import Scene, scene_for
from services.lod.types import Selection, SelectionRequest, SelectionStats

_I32 = np.empty(0, np.int32)
_I64 = np.empty(0, np.int64)
_F64 = np.empty(0, np.float64)


def _previous_globals(previous: Selection | None, scene: Scene, cloud_ids: tuple[Hashable, ...]) -> np.ndarray:
    """Global indices, in this scene, of what the previous selection selected (drawn or loading)."""
    if previous is None or len(previous.selected_global) == 0:
        return _I64
    if previous.scene_token == scene.token:
        return previous.selected_global
    # The set of clouds changed: carry over clouds whose hierarchy is the same object.
    index = {cid: c for c, cid in enumerate(cloud_ids)}
    parts = []
    for pc, cid in enumerate(previous.cloud_ids):
        c = index.get(cid)
        if c is None or pc >= len(previous.cloud_tables) or previous.cloud_tables[pc] != scene.table_ids[c]:
            continue
        for cl, nd in ((previous.draw_cloud, previous.draw_node), (previous.load_cloud, previous.load_node)):
            parts.append(nd[cl == pc] + scene.offsets[c])
    return np.concatenate(parts).astype(np.int64) if parts else _I64


def _run_kernel(scene: Scene, fp, request: SelectionRequest, counters: np.ndarray) -> np.ndarray:
    # Hysteresis protects last frame's selection; without one there is nothing to protect, and
    # new nodes may use the whole budget.
    hysteresis = float(request.hysteresis) if request.previous is not None else 0.0
    n_eyes = fp.planes.shape[1]
    if scene.n_eyes != n_eyes:
        scene.grow(scene.capacity, n_eyes)
    evict = np.empty(len(scene.resident_idx), np.int64)
    while True:
        K.traverse(
            scene.center,
            scene.half,
            scene.radius,
            scene.spacing,
            scene.child_lo,
            scene.child_hi,
            scene.parent,
            scene.own,
            scene.depth,
            scene.cloud,
            scene.roots,
            fp.ref,
            fp.planes,
            fp.eye_rel,
            fp.lin,
            fp.scale,
            fp.focal_px,
            request.budget_points,
            float(request.min_node_px),
            hysteresis,
            bool(request.keep_roots),
            bool(request.partial_nodes),
            scene.resident,
            scene.unavailable,
            scene.prev,
            scene.resident_idx,
            scene.state,
            scene.prio,
            scene.pos,
            scene.heap_p,
            scene.heap_i,
            scene.vis_idx,
            scene.sel_idx,
            scene.sel_prio,
            scene.sel_draw,
            scene.sel_base,
            scene.sel_dist,
            scene.sel_parent_pos,
            scene.sel_depth,
            scene.sel_count,
            evict,
            counters,
        )
        if not counters[K.C_OVERFLOW]:
            return evict[: counters[K.C_NEVICT]]
        scene.grow(min(max(scene.capacity * 4, 1024), scene.n + 1), n_eyes)


def select(request: SelectionRequest) -> Selection:
    """Select the nodes to draw, to load and that may be evicted for this frame (see package doc)."""
    t0 = perf_counter()
    cloud_ids = tuple(c.cloud_id for c in request.clouds)
    n_eyes = len(request.eyes)
    if not request.clouds:
        return _empty(cloud_ids, n_eyes, request.budget_points, perf_counter() - t0)
    scene, cold = scene_for(request.clouds)
    fp = frame_params(request.clouds, request.eyes)
    scene.set_resident(request.resident, cloud_ids)
    scene.set_unavailable(request.unavailable, cloud_ids)
    prev_idx = _previous_globals(request.previous, scene, cloud_ids)
    counters = np.zeros(K.N_COUNTERS, np.int64)
    scene.prev[prev_idx] = True
    try:
        evict = _run_kernel(scene, fp, request, counters)
    finally:
        scene.prev[prev_idx] = False

    nsel = int(counters[K.C_SEL])
    sel = scene.sel_idx[:nsel].copy()
    is_draw = scene.sel_draw[:nsel]
    sizes = point_sizes(
        request.point_size,
        scene.sel_parent_pos[:nsel],
        scene.sel_depth[:nsel],
        scene.sel_base[:nsel],
        request.point_size_px,
        request.point_size_min_px,
        request.point_size_max_px,
    )
    d_rows = np.flatnonzero(is_draw)
    l_rows = np.flatnonzero(~is_draw)
    if len(scene.unavailable_idx):  # passed-through rows are neither drawn nor requested
        l_rows = l_rows[~scene.unavailable[sel[l_rows]]]
    d_glob = sel[d_rows]
    dist = scene.sel_dist[d_rows]  # (n, 1 + eyes)
    depth = scene.depth[d_glob]
    order = front_to_back(dist[:, 0], depth)
    d_rows, d_glob, dist, depth = d_rows[order], d_glob[order], dist[order], depth[order]

    d_cloud = scene.cloud[d_glob]
    l_glob = sel[l_rows]
    l_cloud = scene.cloud[l_glob]
    e_cloud = scene.cloud[evict]
    stats = SelectionStats(
        visited=int(counters[K.C_VISITED]),
        culled_frustum=int(counters[K.C_CULLED]),
        culled_detail=int(counters[K.C_SMALL]),
        over_budget=int(counters[K.C_OVER]),
        drawn_nodes=len(d_rows),
        load_nodes=len(l_rows),
        evict_nodes=len(evict),
        points_selected=int(counters[K.C_PTS_SEL]),
        points_drawn=int(counters[K.C_PTS_DRAW]),
        budget_points=request.budget_points,
        time_ms=(perf_counter() - t0) * 1e3,
        cold=cold,
        points_floor=int(counters[K.C_PTS_FLOOR]),
        unavailable_nodes=int(counters[K.C_UNAVAILABLE]),
    )
    return Selection(
        cloud_ids=cloud_ids,
        draw_cloud=d_cloud,
        draw_node=d_glob - scene.offsets[d_cloud],
        draw_point_size_px=sizes[d_rows],
        draw_distance=dist[:, 0].copy(),
        draw_eye_distance=dist[:, 1:].copy(),
        draw_priority=scene.sel_prio[d_rows],
        draw_depth=depth,
        draw_count=scene.sel_count[d_rows].copy(),
        load_cloud=l_cloud,
        load_node=l_glob - scene.offsets[l_cloud],
        load_priority=scene.sel_prio[l_rows],
        evict_cloud=e_cloud,
        evict_node=evict - scene.offsets[e_cloud],
        points_selected=stats.points_selected,
        points_drawn=stats.points_drawn,
        stats=stats,
        scene_token=scene.token,
        selected_global=sel,
        cloud_tables=scene.table_ids,
    )


def _empty(cloud_ids, n_eyes: int, budget: int, seconds: float) -> Selection:
    stats = SelectionStats(0, 0, 0, 0, 0, 0, 0, 0, 0, budget, seconds * 1e3, False)
    return Selection(
        cloud_ids,
        _I32,
        _I64,
        np.empty(0, np.float32),
        _F64,
        np.empty((0, n_eyes)),
        _F64,
        _I32,
        _I32,
        _I64,
        _F64,
        _I32,
        _I64,
        0,
        0,
        stats,
    )
