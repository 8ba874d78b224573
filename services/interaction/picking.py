"""Picking: snap a query (a world point, or a ray) to an actual data point, in float64 world units.

Runs in the interaction process, never in render's frame loop: it reads the nodes it needs from
the memory-mapped dataset (:func:`protocol.dataset.open_dataset`), so a picked point carries the
exact quantized integers of the input and its world coordinates ``int * scale + offset`` in
float64 (no float32 node-relative positions, no jitter at UTM scale).

Candidates are the nodes render reports resident (what the user sees; ``scope="resident"``) or
every node of the cloud (``scope="all"``: the exact nearest point of the whole dataset). Either
way the per-node bounding boxes (tight over each subtree, so they contain the node's own points)
prune the search: nodes are visited nearest box first and the search stops at the first box
farther away than the best point found. A handful of node reads per pick.

Ray picks return the *first* point along the ray (smallest ray parameter ``t > 0``) whose
distance from the ray is at most ``radius + t * tan_px`` world units: a cylinder of ``radius``
plus a cone of a few pixels around the line of sight, so a pick is as forgiving near as far.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from protocol.crs import crs_unit
from protocol.dataset import Dataset


@dataclass(frozen=True)
class Hit:
    cloud: int
    node: int
    index: int  # row of the point inside the node's record batch
    quantized: tuple[int, int, int]  # the stored integers (world = int * scale + offset)
    world: tuple[float, float, float]
    offset: float  # world units: query -> point (nearest) or ray -> point (ray)
    t: float | None = None  # world units along the ray (ray picks)
    nodes_read: int = 0


class CloudIndex:
    """One cloud's hierarchy and a small LRU of node coordinates (int64) for picking."""

    def __init__(self, ds: Dataset, cache_points: int = 2_000_000):
        self.ds = ds
        self.nodes = ds.nodes
        self.scale = ds.scale
        self.offset = ds.offset
        self.unit = crs_unit(ds.meta.crs_wkt, ds.meta.crs_geotiff_keys)
        self._cache: OrderedDict[int, np.ndarray] = OrderedDict()
        self._cached = 0
        self.cache_points = int(cache_points)
        self.reads = 0

    def ints(self, node: int) -> np.ndarray:
        node = int(node)
        a = self._cache.get(node)
        if a is not None:
            self._cache.move_to_end(node)
            return a
        a = self.ds.node_xyz_int(node)
        self.reads += 1
        self._cache[node] = a
        self._cached += len(a)
        while self._cached > self.cache_points and len(self._cache) > 1:
            _, old = self._cache.popitem(last=False)
            self._cached -= len(old)
        return a

    def world(self, node: int) -> np.ndarray:
        return self.ints(node) * self.scale + self.offset

    def candidates(self, resident: np.ndarray | None) -> np.ndarray:
        """Node ids to search: the resident ones (valid ids only) or, with None, every node."""
        n = len(self.nodes)
        if resident is None:
            return np.arange(n, dtype=np.int64)
        r = np.asarray(resident, np.int64)
        return np.unique(r[(r >= 0) & (r < n)])

    def hit(self, cloud: int, node: int, i: int, offset: float, t: float | None, reads: int) -> Hit:
        q = self.ints(node)[i]
        w = q * self.scale + self.offset
        return Hit(
            cloud,
            int(node),
            int(i),
            tuple(int(v) for v in q),
            tuple(float(v) for v in w),
            float(offset),
            None if t is None else float(t),
            reads,
        )


def _best_first(index: CloudIndex, nodes: np.ndarray, bound: np.ndarray, best: float, score):
    """Visit ``nodes`` in increasing ``bound`` (a lower bound of any score in the node) and keep
    the best ``score(points, best) -> (value, i, *extra) | None``; stop once a node's bound is
    above the best found. Returns (best, (node, i, *extra) or None, nodes read)."""
    where, reads = None, 0
    for k in np.argsort(bound, kind="stable").tolist():
        if bound[k] > best:
            break
        node = int(nodes[k])
        w = index.world(node)
        reads += 1
        if len(w) == 0:
            continue
        found = score(w, best)
        if found is not None:
            best, where = found[0], (node, *found[1:])
    return best, where, reads


def nearest(index: CloudIndex, cloud: int, q, radius: float, nodes: np.ndarray) -> Hit | None:
    """The data point nearest to ``q`` (world) among ``nodes``, if one is within ``radius``."""
    q = np.asarray(q, np.float64).reshape(3)
    if len(nodes) == 0:
        return None
    lo, hi = index.nodes.bbox_min[nodes], index.nodes.bbox_max[nodes]
    gap = np.maximum(np.maximum(lo - q, q - hi), 0.0)

    def closest(w, best):
        v = w - q
        dd = np.einsum("ij,ij->i", v, v)
        i = int(np.argmin(dd))
        return (float(dd[i]), i) if dd[i] <= best else None

    best, where, reads = _best_first(index, nodes, np.einsum("ij,ij->i", gap, gap), float(radius) ** 2, closest)
    if where is None:
        return None
    return index.hit(cloud, where[0], where[1], best**0.5, None, reads)


def _slabs(o: np.ndarray, d: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Entry and exit ray parameters of boxes (inf/-inf when missed), vectorised."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        t1, t2 = (lo - o) * inv, (hi - o) * inv
    parallel = d == 0.0
    inside = (lo <= o) & (o <= hi)
    tmin = np.where(parallel, np.where(inside, -np.inf, np.inf), np.minimum(t1, t2))
    tmax = np.where(parallel, np.where(inside, np.inf, -np.inf), np.maximum(t1, t2))
    return tmin.max(axis=1), tmax.min(axis=1)


def first_on_ray(index: CloudIndex, cloud: int, o, d, radius: float, tan_px: float, nodes: np.ndarray) -> Hit | None:
    """The first data point along the ray ``o + t d`` (world, ``d`` unit) within
    ``radius + t * tan_px`` of it, among ``nodes``."""
    o = np.asarray(o, np.float64).reshape(3)
    d = np.asarray(d, np.float64).reshape(3)
    d = d / np.linalg.norm(d)
    if len(nodes) == 0:
        return None
    lo, hi = index.nodes.bbox_min[nodes], index.nodes.bbox_max[nodes]
    # grow every box by the widest pick radius it can need (at its far corner)
    far = np.linalg.norm((lo + hi) / 2 - o, axis=1) + np.linalg.norm(hi - lo, axis=1) / 2
    grow = (radius + far * tan_px)[:, None]
    tn, tf = _slabs(o, d, lo - grow, hi + grow)
    ok = (tf >= 0.0) & (tn <= tf)
    tn = np.maximum(tn, 0.0)
    cand = np.nonzero(ok)[0]

    def first(w, best_t):
        v = w - o
        t = v @ d
        perp = np.linalg.norm(v - t[:, None] * d, axis=1)
        good = (t > 0.0) & (perp <= radius + t * tan_px) & (t < best_t)
        if not good.any():
            return None
        idx = np.nonzero(good)[0]
        i = int(idx[np.argmin(t[idx])])
        return float(t[i]), i, float(perp[i])

    best_t, where, reads = _best_first(index, nodes[cand], tn[cand], np.inf, first)
    if where is None:
        return None
    return index.hit(cloud, where[0], where[1], where[2], best_t, reads)
