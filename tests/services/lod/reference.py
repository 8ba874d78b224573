"""Brute-force references the LoD tests compare against: every node, every corner, no cleverness."""

from __future__ import annotations

import numpy as np

from protocol.dataset import NodeTable


def corners(bmin: np.ndarray, bmax: np.ndarray) -> np.ndarray:
    """(n, 8, 3) box corners."""
    sel = np.array([[(i >> k) & 1 for k in range(3)] for i in range(8)], dtype=bool)
    return np.where(sel[None, :, :], bmax[:, None, :], bmin[:, None, :])


def outside_eye(nodes: NodeTable, model: np.ndarray, eye, origin=None) -> np.ndarray:
    """(n,) True where all 8 corners of a node are behind one clip plane of ``eye``.

    Corners go through P @ V @ M in float64; with ``origin`` they are taken relative to it first
    (translation folded into the matrix) so the check stays exact at UTM scale.
    """
    cs = corners(np.asarray(nodes.bbox_min, float), np.asarray(nodes.bbox_max, float))
    m = eye.proj @ eye.view @ model
    if origin is not None:
        t = np.eye(4)
        t[:3, 3] = origin
        m = m @ t
        cs = cs - np.asarray(origin)
    h = np.concatenate([cs, np.ones(cs.shape[:2] + (1,))], axis=2)
    clip = h @ m.T  # (n, 8, 4)
    x, y, z, w = (clip[..., i] for i in range(4))
    zlo = (w + z) if eye.depth_range == "neg_one_to_one" else z
    tests = [w + x, w - x, w + y, w - y, zlo, w - z]
    return np.any(np.stack([np.all(t < 0, axis=1) for t in tests]), axis=0)


def outside_all(nodes, model, eyes, origin=None) -> np.ndarray:
    out = np.ones(len(nodes), bool)
    for e in eyes:
        out &= outside_eye(nodes, model, e, origin)
    return out


def eye_position(eye, model=np.eye(4)) -> np.ndarray:
    p = np.linalg.solve(eye.view @ model, [0, 0, 0, 1.0])
    return p[:3] / p[3]


def projected_size(nodes: NodeTable, eyes, model=np.eye(4)) -> np.ndarray:
    """Largest over eyes of 2 r f / d with r the half diagonal (uniform-scale, rotation model)."""
    bmin, bmax = np.asarray(nodes.bbox_min, float), np.asarray(nodes.bbox_max, float)
    c = (bmin + bmax) / 2
    s = np.linalg.norm(model[:3, :3], 2)
    r = np.linalg.norm((bmax - bmin) / 2, axis=1) * s
    best = np.zeros(len(nodes))
    for e in eyes:
        p = eye_position(e, model)
        d = np.linalg.norm(c - p, axis=1) * s
        best = np.maximum(best, 2 * r * e.focal_px / d)
        inside = np.all((p >= bmin) & (p <= bmax), axis=1)
        best[inside] = np.inf
    return best


def ancestors(nodes: NodeTable, n: int) -> list[int]:
    out = []
    p = int(nodes.parent[n])
    while p >= 0:
        out.append(p)
        p = int(nodes.parent[p])
    return out


def all_nodes(cloud_id, nodes: NodeTable) -> dict:
    return {cloud_id: np.arange(len(nodes))}


def hand_tree(boxes, parents, own, spacing) -> NodeTable:
    """A NodeTable from explicit boxes [(min, max), ...] and parent ids (children in id order)."""
    n = len(parents)
    parent = np.asarray(parents, np.int32)
    lo = np.full(n, -1, np.int32)
    hi = np.full(n, -1, np.int32)
    for i in range(1, n):
        p = parent[i]
        if lo[p] < 0:
            lo[p] = i
        else:
            hi[p] = i
    depth = np.zeros(n, np.int16)
    for i in range(1, n):
        depth[i] = depth[parent[i]] + 1
    own = np.asarray(own, np.int64)
    sub = own.copy()
    for i in range(n - 1, 0, -1):
        sub[parent[i]] += sub[i]
    return NodeTable(
        parent=parent,
        child_lo=lo,
        child_hi=hi,
        depth=depth,
        split_axis=np.where(lo >= 0, 0, -1).astype(np.int8),
        split_value=np.zeros(n),
        bbox_min=np.array([b[0] for b in boxes], float),
        bbox_max=np.array([b[1] for b in boxes], float),
        own_count=own,
        subtree_count=sub,
        spacing=np.asarray(spacing, float),
        file=np.zeros(n, np.int32),
        batch=np.arange(n, dtype=np.int32),
    )
