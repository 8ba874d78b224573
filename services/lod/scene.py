"""Per-hierarchy arrays, computed once and memoised: the traversal touches no NodeTable column.

A *scene* is the ordered set of loaded clouds. Its arrays concatenate every cloud's nodes under
global indices (cloud ``c``'s node ``n`` is ``offsets[c] + n``), so one heap serves every cloud
and the budget is shared exactly as the paper shares its memory budget. Building a scene is
O(nodes) numpy work (tens of ms for 1M nodes); it happens when the set of clouds changes, not per
frame. The cache is keyed by the identity of the NodeTables (they are immutable), holds at most
:data:`MAX_SCENES` scenes, and drops any whose tables were garbage collected.

The scene also owns per-node scratch arrays (state, priority, position) that the kernel resets
after each call, and the resident and unavailable masks, each updated only when the caller passes
a new object for it. A scene is therefore used by one selection at a time (one LoD loop), not re-entrant.
"""

from __future__ import annotations

import itertools
import weakref
from collections import OrderedDict
from collections.abc import Hashable, Mapping
from typing import Any

import numpy as np

from protocol.dataset import NodeTable
from services.lod.types import CloudView

MAX_SCENES = 4
_tokens = itertools.count(1)


def effective_spacing(nodes: NodeTable, half: np.ndarray) -> np.ndarray:
    """World spacing of each node's own points: the table's, or one derived from the box.

    Why derived: a degenerate or hand-built table may carry spacing 0; the paper sizes points
    from the box, so fall back to sqrt(area of the two largest extents / points) (a surface), or
    length / points for a line, or 0 for a single location.
    """
    sp = np.asarray(nodes.spacing, dtype=np.float64).copy()
    bad = ~(np.isfinite(sp) & (sp > 0))
    if np.any(bad):
        ext = np.sort(2.0 * half[bad], axis=1)  # ascending
        cnt = np.maximum(np.asarray(nodes.own_count, dtype=np.float64)[bad], 1.0)
        area = ext[:, 2] * ext[:, 1]
        sp[bad] = np.where(area > 0, np.sqrt(area / cnt), ext[:, 2] / cnt)
    return sp


class Scene:
    """Concatenated per-node arrays of an ordered tuple of NodeTables plus reusable scratch."""

    def __init__(self, tables: tuple[NodeTable, ...]):
        self.token = next(_tokens)
        self.refs = tuple(weakref.ref(t) for t in tables)
        self.table_ids = tuple(id(t) for t in tables)
        sizes = np.array([len(t) for t in tables], dtype=np.int64)
        self.offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        n = int(self.offsets[-1])
        self.n = n
        self.center = np.empty((n, 3))
        self.half = np.empty((n, 3))
        self.radius = np.empty(n)
        self.spacing = np.empty(n)
        self.child_lo = np.empty(n, np.int32)
        self.child_hi = np.empty(n, np.int32)
        self.parent = np.empty(n, np.int32)
        self.own = np.empty(n, np.int64)
        self.depth = np.empty(n, np.int32)
        self.cloud = np.empty(n, np.int32)
        for c, t in enumerate(tables):
            lo, hi = int(self.offsets[c]), int(self.offsets[c + 1])
            bmin = np.asarray(t.bbox_min, dtype=np.float64)
            bmax = np.asarray(t.bbox_max, dtype=np.float64)
            half = np.abs(bmax - bmin) * 0.5
            self.center[lo:hi] = (bmin + bmax) * 0.5
            self.half[lo:hi] = half
            sp = effective_spacing(t, half)
            self.spacing[lo:hi] = sp
            # Sphere radius never below half a spacing: a one-point node still has a footprint.
            self.radius[lo:hi] = np.maximum(np.linalg.norm(half, axis=1), 0.5 * sp)
            for src, dst in ((t.child_lo, self.child_lo), (t.child_hi, self.child_hi), (t.parent, self.parent)):
                a = np.asarray(src, dtype=np.int64)
                dst[lo:hi] = np.where(a >= 0, a + lo, -1)
            self.own[lo:hi] = np.maximum(np.asarray(t.own_count, dtype=np.int64), 0)
            self.depth[lo:hi] = np.asarray(t.depth, dtype=np.int32)
            self.cloud[lo:hi] = c
        self.roots = self.offsets[:-1].copy()
        self.roots = self.roots[sizes > 0]
        # scratch, reset by the kernel after every call
        self.state = np.zeros(n, np.int8)
        self.prio = np.full(n, -np.inf)
        self.pos = np.full(n, -1, np.int32)
        self.prev = np.zeros(n, np.bool_)
        self.resident = np.zeros(n, np.bool_)
        self.resident_idx = np.empty(0, np.int64)
        self._resident_obj: Any = None
        self._resident_key: tuple = ()
        self.unavailable = np.zeros(n, np.bool_)  # points that do not read (services.lod.kernel)
        self.unavailable_idx = np.empty(0, np.int64)
        self._unavailable_obj: Any = None
        self._unavailable_key: tuple = ()
        self.capacity = 0
        self.grow(min(n + len(self.roots), 8192))

    def alive(self) -> bool:
        return all(r() is not None for r in self.refs)

    def grow(self, selected: int, n_eyes: int | None = None) -> None:
        """Output buffers for up to ``selected`` selected nodes (evaluated: 2 per selected + roots)."""
        self.capacity = int(selected)
        self.n_eyes = int(n_eyes if n_eyes is not None else getattr(self, "n_eyes", 2))
        vis = 2 * self.capacity + len(self.roots) + 2
        self.heap_p = np.empty(vis)
        self.heap_i = np.empty(vis, np.int64)
        self.vis_idx = np.empty(vis, np.int64)
        self.sel_idx = np.empty(self.capacity, np.int64)
        self.sel_prio = np.empty(self.capacity)
        self.sel_draw = np.empty(self.capacity, np.bool_)
        self.sel_base = np.empty(self.capacity)
        self.sel_dist = np.empty((self.capacity, 1 + self.n_eyes))  # pair, then each eye
        self.sel_parent_pos = np.empty(self.capacity, np.int32)
        self.sel_depth = np.empty(self.capacity, np.int32)
        self.sel_count = np.empty(self.capacity, np.int64)  # points to draw (fewer than own: a partial node)

    def set_resident(self, resident: frozenset | Mapping[Hashable, Any], cloud_ids: tuple) -> None:
        """Update the resident mask; a no-op when the same object (and clouds) come again."""
        if resident is self._resident_obj and cloud_ids == self._resident_key:
            return
        self.resident_idx = self._set_mask(self.resident, self.resident_idx, resident, cloud_ids)
        self._resident_obj, self._resident_key = resident, cloud_ids

    def set_unavailable(self, unavailable: frozenset | Mapping[Hashable, Any], cloud_ids: tuple) -> None:
        """Update the unavailable mask (nodes whose points do not read), memoised like the resident one."""
        if unavailable is self._unavailable_obj and cloud_ids == self._unavailable_key:
            return
        self.unavailable_idx = self._set_mask(self.unavailable, self.unavailable_idx, unavailable, cloud_ids)
        self._unavailable_obj, self._unavailable_key = unavailable, cloud_ids

    def _set_mask(self, mask: np.ndarray, old_idx: np.ndarray, nodes_of, cloud_ids: tuple) -> np.ndarray:
        """Set ``mask`` to the nodes of ``nodes_of`` (a frozenset of (cloud_id, node) or a mapping
        cloud_id -> node ids), clearing ``old_idx``; returns the set indices, ascending."""
        mask[old_idx] = False
        index = {cid: c for c, cid in enumerate(cloud_ids)}
        parts = []
        if isinstance(nodes_of, Mapping):
            for cid, nodes in nodes_of.items():
                c = index.get(cid)
                if c is not None:
                    parts.append(self._globals(c, np.asarray(nodes, dtype=np.int64).ravel()))
        elif len(nodes_of):
            # Vectorised: zip(*) and map() run in C, ~0.15 us a key instead of ~1.3 in a loop.
            cids, nodes = zip(*nodes_of)
            c = np.fromiter(map(index.get, cids, itertools.repeat(-1)), np.int64, len(cids))
            n = np.fromiter(nodes, np.int64, len(nodes))
            size = (self.offsets[1:] - self.offsets[:-1])[np.maximum(c, 0)]
            ok = (c >= 0) & (n >= 0) & (n < size)
            parts.append(n[ok] + self.offsets[c[ok]])
        total = sum(len(p) for p in parts)
        if total == 0:
            return np.empty(0, np.int64)
        if total * 32 < self.n:  # few: sort them (a scan of a 1M-node mask costs ~0.5 ms)
            idx = np.unique(np.concatenate(parts))
            mask[idx] = True
            return idx
        for p in parts:  # many: a scan of the mask beats a sort
            mask[p] = True
        return np.flatnonzero(mask)

    def _globals(self, c: int, nodes: np.ndarray) -> np.ndarray:
        size = self.offsets[c + 1] - self.offsets[c]
        nodes = nodes[(nodes >= 0) & (nodes < size)]
        return nodes + self.offsets[c]


_cache: OrderedDict[tuple[int, ...], Scene] = OrderedDict()


def scene_for(clouds: tuple[CloudView, ...]) -> tuple[Scene, bool]:
    """The scene for these clouds' tables (in this order) and whether it was just built."""
    tables = tuple(c.nodes for c in clouds)
    key = tuple(id(t) for t in tables)
    scene = _cache.get(key)
    if scene is not None and all(r() is t for r, t in zip(scene.refs, tables)):
        _cache.move_to_end(key)
        return scene, False
    for k in [k for k, s in _cache.items() if not s.alive()]:
        del _cache[k]
    scene = Scene(tables)
    _cache[key] = scene
    while len(_cache) > MAX_SCENES:
        _cache.popitem(last=False)
    return scene, True


def clear_cache() -> None:
    _cache.clear()
