"""Per-frame CPU work, vectorised: draw list -> indirect commands + per-draw records.

This is the whole CPU cost of a frame that depends on the node count, so it is numpy only: one
key -> row gather, one float64 matmul of all node origins per cloud (both eyes at once), an
order check (and a sort only when the list is not front to back already), and a few column
writes into the two arrays for the GPU.

Float64 matters here: node origins are world (UTM) coordinates. What reaches the GPU per node is
``proj @ view @ model @ (origin, 1)`` - the node origin in clip space, a number of the size of its
distance to the eye - and per cloud and eye the rotation part ``proj @ view @ model`` without
translation. The vertex shader computes ``clip = PR * (pos, 0) + c``: no large number is ever
added in float32.

The per-draw records are read as *instanced vertex attributes* (base instance = draw index)
rather than from an SSBO indexed by gl_DrawIDARB: on llvmpipe the fixed-function instanced fetch
is about 2x cheaper per vertex than an SSBO load, and it needs nothing beyond GL 4.2.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .node_store import NodeStore

DRAW_FLOATS = 12  # per draw: vec4 clip translation eye 0, eye 1, vec4 (size, elevation, level, layout)
# moderngl's render_indirect steps 20 bytes per command for arrays too (DrawArraysIndirectCommand
# is 16): pad each command with a fifth word
INDIRECT_WORDS = 5
SORT_TOLERANCE = 0.05


@dataclass
class Frame:
    indirect: np.ndarray  # (n, 5) uint32: count, instance count, first, base instance, pad
    draws: np.ndarray  # (n, DRAW_FLOATS) float32
    groups: list  # (cloud, first command, command count): one multi-draw per group
    pr: np.ndarray  # (clouds, 2, 4, 4) float32: proj @ view @ model rotation, per eye
    zrow: np.ndarray  # (clouds, 3) float32: world elevation row of each cloud's model
    points: int
    nodes: int


def cloud_matrices(store: NodeStore, views, projs) -> tuple[np.ndarray, np.ndarray]:
    """(clouds, 2, 4, 4) float64 clip-from-cloud matrices for both eyes (one eye: repeated)."""
    vs = [np.asarray(v, np.float64) for v in views]
    ps = [np.asarray(p, np.float64) for p in projs]
    vs, ps = (vs + vs)[:2], (ps + ps)[:2]
    models = store.models or [np.eye(4)]
    full = np.empty((len(models), 2, 4, 4), np.float64)
    for c, model in enumerate(models):
        for e in range(2):
            full[c, e] = ps[e] @ vs[e] @ model
    zrow = np.array([m[2, :3] for m in models], np.float32)
    return full, zrow


def eye_midpoints(store: NodeStore, views) -> np.ndarray:
    """The midpoint of the eyes in each cloud's frame (float64), for the front-to-back order."""
    mid = np.mean([np.linalg.inv(np.asarray(v, np.float64))[:3, 3] for v in views], axis=0)
    models = store.models or [np.eye(4)]
    return np.array([(np.linalg.inv(m) @ np.r_[mid, 1.0])[:3] for m in models])


def build_frame(
    store: NodeStore,
    keys: np.ndarray,
    sizes: np.ndarray,
    views,
    projs,
    instances: int,
    order: str = "front_to_back",
    counts: np.ndarray | None = None,
) -> Frame:
    """Assemble one frame's GPU inputs for the resident subset of ``keys``.

    ``order``: "front_to_back" (reverse painter's: the given order when it is roughly front to
    back already, else sorted by distance from the eyes), "pool" (storage order in the pool, i.e. no
    particular depth order: what reverse painter's off means when the selection always sends a
    front-to-back list), or "given".
    """
    if order not in ("front_to_back", "pool", "given"):
        raise ValueError(f"unknown draw order {order!r}.")
    keys = np.asarray(keys, np.int64)
    sizes = np.asarray(sizes, np.float32)
    rows, hit = store.rows_of(keys)
    if counts is not None:
        counts = np.asarray(counts, np.int64)
    if not hit.all():
        rows, sizes = rows[hit], sizes[hit]
        counts = counts[hit] if counts is not None else None
    n = len(rows)
    full, zrow = cloud_matrices(store, views, projs)
    rec = store.record[rows]  # one gather per frame
    origin = np.ascontiguousarray(rec[:, 0:3])  # BLAS path: 4x faster matmul
    multi = len(full) > 1
    cloud = rec[:, 5].astype(np.intp) if multi else None
    pick = None  # reorder of rows, if any
    if order == "pool" and n > 1:
        pick = np.argsort(rec[:, 8], kind="stable")
    elif order == "front_to_back" and n > 1:
        # distance of each node origin from the eyes' midpoint, the measure services.lod sorts
        # by, so its lists pass the check as they are; re-sort only when more than
        # SORT_TOLERANCE of neighbouring pairs are out of order - early-z needs a rough order
        eye_c = eye_midpoints(store, views)  # (clouds, 3), cloud frames
        d = origin - (eye_c[cloud] if multi else eye_c[0])
        dist = (d * d) @ np.ones(3)
        if np.count_nonzero(np.diff(dist) < 0) > SORT_TOLERANCE * n:
            pick = np.argsort(dist)
    if pick is not None:
        rec, sizes, origin = rec[pick], sizes[pick], origin[pick]
        cloud = cloud[pick] if multi else None
        counts = counts[pick] if counts is not None else None
    groups = [(0, 0, n)]
    if multi:
        by_cloud = np.argsort(cloud, kind="stable")  # clouds drawn one after another
        rec, sizes, origin, cloud = rec[by_cloud], sizes[by_cloud], origin[by_cloud], cloud[by_cloud]
        counts = counts[by_cloud] if counts is not None else None
        ids, first, count = np.unique(cloud, return_index=True, return_counts=True)
        groups = [(int(i), int(f), int(k)) for i, f, k in zip(ids, first, count)]
        m = full.reshape(len(full), 8, 4)[cloud]
        c = np.einsum("nij,nj->ni", m[:, :, :3], origin) + m[:, :, 3]
    else:
        m = full[0].reshape(8, 4)  # rows: eye 0 x,y,z,w, eye 1 x,y,z,w
        c = origin @ np.ascontiguousarray(m[:, :3].T) + m[:, 3]  # (n, 8) float64
    draws = np.empty((n, DRAW_FLOATS), np.float32)
    draws[:, 0:8] = c
    draws[:, 8] = sizes
    draws[:, 9:12] = rec[:, [3, 4, 6]]  # elevation, level, layout
    indirect = np.zeros((n, INDIRECT_WORDS), np.uint32)
    indirect[:, 0] = rec[:, 7] if counts is None else np.minimum(rec[:, 7], np.maximum(counts, 0))
    indirect[:, 1] = instances
    indirect[:, 2] = rec[:, 8]
    indirect[:, 3] = np.arange(n, dtype=np.uint32)  # base instance = draw record
    pr = full.copy()
    pr[:, :, :, 3] = 0.0  # rotation part only
    return Frame(indirect, draws, groups, pr.astype(np.float32), zrow, int(indirect[:, 0].sum(dtype=np.int64)), n)
