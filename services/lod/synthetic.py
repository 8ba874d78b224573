"""Synthetic inputs for tests and benchmarks: a balanced kd-tree over terrain, and stereo eyes.

Why here and not in tests/: the benchmark, the tests and the runtime engineer's simulated runs
all need the same realistic hierarchy (a 4 km terrain, tens of metres of relief, thin boxes,
spacing shrinking by sqrt(2) per level as a surface's should) without building a dataset.
"""

from __future__ import annotations

import math

import numpy as np

from protocol.camera import EYE_NEAR, projection_from_tangents
from protocol.dataset import NodeTable
from services.lod.types import Eye


def _height(x: np.ndarray, y: np.ndarray, relief: float) -> np.ndarray:
    return relief * (
        0.5 * np.sin(x / 310.0) * np.cos(y / 370.0)
        + 0.3 * np.sin(x / 57.0 + y / 83.0)
        + 0.2 * np.cos(x / 23.0 - y / 19.0)
    )


def terrain_nodes(
    n_nodes: int,
    size: tuple[float, float] = (4000.0, 4000.0),
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0),
    relief: float = 40.0,
    points_per_node: int = 10_000,
    seed: int = 0,
) -> NodeTable:
    """A balanced kd-tree NodeTable of exactly ``n_nodes`` nodes (heap layout: children of i are
    2i+1 and 2i+2), split across the longer horizontal axis near the middle; boxes are tight to
    a height field sampled on a 3x3 grid (plus 2 m for vegetation) and contain their children.
    With an even count the last inner node has one child (child_hi = -1)."""
    if n_nodes < 1:
        raise ValueError("n_nodes must be at least 1")
    rng = np.random.default_rng(seed)
    n = int(n_nodes)
    ox, oy, oz = (float(v) for v in origin)
    bmin = np.zeros((n, 3))
    bmax = np.zeros((n, 3))
    bmin[0, :2] = (ox, oy)
    bmax[0, :2] = (ox + size[0], oy + size[1])
    idx = np.arange(n)
    lo_child = 2 * idx + 1
    hi_child = 2 * idx + 2
    child_lo = np.where(lo_child < n, lo_child, -1)
    child_hi = np.where(hi_child < n, hi_child, -1)
    child_hi = np.where(child_lo >= 0, child_hi, -1)
    parent = np.where(idx > 0, (idx - 1) // 2, -1)
    depth = np.floor(np.log2(idx + 1.0)).astype(np.int16)
    split_axis = np.full(n, -1, np.int8)
    split_value = np.full(n, np.nan)
    levels = int(depth.max()) + 1
    for lev in range(levels):
        a, b = (1 << lev) - 1, min((1 << (lev + 1)) - 1, n)
        inner = np.arange(a, b)[child_lo[a:b] >= 0]
        if len(inner) == 0:
            continue
        ext = bmax[inner, :2] - bmin[inner, :2]
        axis = (ext[:, 1] > ext[:, 0]).astype(np.int64)
        frac = rng.uniform(0.42, 0.58, len(inner))
        sv = bmin[inner, axis] + frac * ext[np.arange(len(inner)), axis]
        split_axis[inner] = axis
        split_value[inner] = sv
        for ch, is_lo in ((child_lo[inner], True), (child_hi[inner], False)):
            ok = ch >= 0
            c, par, ax, v = ch[ok], inner[ok], axis[ok], sv[ok]
            bmin[c] = bmin[par]
            bmax[c] = bmax[par]
            if is_lo:
                bmax[c, ax] = v
            else:
                bmin[c, ax] = v
    # z from the height field, then make every parent contain its children (bottom-up)
    zs = []
    for fx in (0.0, 0.5, 1.0):
        for fy in (0.0, 0.5, 1.0):
            x = bmin[:, 0] + fx * (bmax[:, 0] - bmin[:, 0])
            y = bmin[:, 1] + fy * (bmax[:, 1] - bmin[:, 1])
            zs.append(_height(x - ox, y - oy, relief))
    zs = np.stack(zs)
    bmin[:, 2] = oz + zs.min(axis=0)
    bmax[:, 2] = oz + zs.max(axis=0) + 2.0
    own = rng.integers(int(points_per_node * 0.8), int(points_per_node * 1.2) + 1, n).astype(np.int64)
    subtree = own.copy()
    for lev in range(levels - 1, 0, -1):
        a, b = (1 << lev) - 1, min((1 << (lev + 1)) - 1, n)
        ch = np.arange(a, b)
        par = parent[ch]
        np.minimum.at(bmin, par, bmin[ch])
        np.maximum.at(bmax, par, bmax[ch])
        np.add.at(subtree, par, subtree[ch])
    area = (bmax[:, 0] - bmin[:, 0]) * (bmax[:, 1] - bmin[:, 1])
    spacing = np.sqrt(area / own)
    return NodeTable(
        parent=parent.astype(np.int32),
        child_lo=child_lo.astype(np.int32),
        child_hi=child_hi.astype(np.int32),
        depth=depth,
        split_axis=split_axis,
        split_value=split_value,
        bbox_min=bmin,
        bbox_max=bmax,
        own_count=own,
        subtree_count=subtree,
        spacing=spacing,
        file=np.zeros(n, np.int32),
        batch=idx.astype(np.int32),
    )


def look_view(position, yaw_deg: float, pitch_deg: float) -> np.ndarray:
    """View matrix of a camera at ``position`` (world z up), yaw about z from +x, pitch up."""
    yaw, pitch = math.radians(yaw_deg), math.radians(pitch_deg)
    f = np.array([math.cos(pitch) * math.cos(yaw), math.cos(pitch) * math.sin(yaw), math.sin(pitch)])
    right = np.cross(f, [0.0, 0.0, 1.0])
    if np.linalg.norm(right) < 1e-9:
        right = np.array([1.0, 0.0, 0.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, f)
    v = np.eye(4)
    v[0, :3], v[1, :3], v[2, :3] = right, up, -f
    v[:3, 3] = -v[:3, :3] @ np.asarray(position, dtype=np.float64)
    return v


#: per-eye tangents of an HTC Vive-like headset (left eye; the right one is mirrored)
VIVE_TANGENTS = (-1.39, 1.24, -1.47, 1.46)
VIVE_VIEWPORT = (1512, 1680)


def stereo_eyes(
    position,
    yaw_deg: float = 0.0,
    pitch_deg: float = 0.0,
    ipd: float = 0.064,
    tangents=VIVE_TANGENTS,
    viewport=VIVE_VIEWPORT,
    near: float = EYE_NEAR,
    far: float | None = 5000.0,
    depth_range: str = "neg_one_to_one",
    reverse_z: bool = False,
) -> tuple[Eye, Eye]:
    """Left and right eyes of a head at ``position`` looking along (yaw, pitch)."""
    head = look_view(position, yaw_deg, pitch_deg)
    l, r, b, t = tangents
    eyes = []
    for side, tans in ((-1.0, (l, r, b, t)), (1.0, (-r, -l, b, t))):
        offset = np.eye(4)
        offset[0, 3] = -side * ipd / 2.0  # eye = head translated along its right axis
        eyes.append(
            Eye(
                view=offset @ head,
                proj=projection_from_tangents(tans, near, far, depth_range, reverse_z),
                viewport=viewport,
                depth_range=depth_range,
            )
        )
    return eyes[0], eyes[1]
