"""Per-frame CPU work, vectorised: draw list -> indirect commands + per-draw records.

This is the whole CPU cost of a frame that depends on the node count, so it is numpy only: one
vectorised key lookup, one float64 transform of all node origins per (eye, cloud), one argsort
for front-to-back order, and two byte buffers for the GPU. Float64 matters here: node origins are
world (UTM) coordinates, and only ``view @ model @ origin`` - a small eye-space vector - is cast
to float32, so the GPU never sees a large number.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .residency import Residency

DRAW_FLOATS = 12        # std430 struct Draw { vec4 t0; vec4 t1; vec4 info; }
CLOUD_FLOATS = 36       # std430 struct Cloud { mat4 rot[2]; vec4 zrow; }
# moderngl's render_indirect steps 20 bytes per command for arrays too (DrawArraysIndirectCommand
# is 16): pad each command with a fifth word
INDIRECT_WORDS = 5


@dataclass
class Frame:
    indirect: np.ndarray    # (n, 5) uint32: count, instance count, first, base instance, pad
    draws: np.ndarray       # (n, DRAW_FLOATS) float32
    clouds: np.ndarray      # (c, CLOUD_FLOATS) float32
    points: int
    nodes: int


def build_frame(res: Residency, keys: np.ndarray, sizes: np.ndarray, views: list[np.ndarray],
                instances: int, front_to_back: bool) -> Frame:
    """Assemble one frame's GPU inputs for the resident subset of ``keys`` (in the given order)."""
    keys = np.asarray(keys, np.int64)
    rows, hit = res.rows_of(keys)
    if not hit.all():
        rows, sizes = rows[hit], np.asarray(sizes)[hit]
    n = len(rows)
    origin = res.origin[rows]
    cloud = res.cloud[rows]
    n_clouds = max(len(res.models), 1)
    vs = [np.asarray(v, np.float64) for v in views] + [np.asarray(views[-1], np.float64)] * (2 - len(views))
    t = np.empty((2, n, 3), np.float64)
    clouds = np.zeros((n_clouds, CLOUD_FLOATS), np.float32)
    single = len(res.models) <= 1
    for c, model in enumerate(res.models or [np.eye(4)]):
        sel = slice(None) if single else cloud == c
        for e, v in enumerate(vs):
            vm = v @ model
            t[e][sel] = origin[sel] @ vm[:3, :3].T + vm[:3, 3]
            rot = np.eye(4)
            rot[:3, :3] = vm[:3, :3]
            clouds[c, e * 16:(e + 1) * 16] = rot.T.reshape(16)     # column-major for GLSL
        clouds[c, 32:35] = model[2, :3]
    if front_to_back and n > 1:
        mid = 0.5 * (t[0] + t[1])
        order = np.argsort(np.einsum("ij,ij->i", mid, mid), kind="stable")
        rows, sizes, t, cloud = rows[order], np.asarray(sizes)[order], t[:, order], cloud[order]
    draws = np.empty((n, DRAW_FLOATS), np.float32)
    draws[:, 0:3] = t[0]
    draws[:, 3] = sizes
    draws[:, 4:7] = t[1]
    draws[:, 7] = res.elevation[rows]
    draws[:, 8] = res.level[rows]
    draws[:, 9] = cloud
    draws[:, 10] = res.layout[rows]
    draws[:, 11] = 0.0
    indirect = np.zeros((n, INDIRECT_WORDS), np.uint32)
    counts = res.count[rows]
    indirect[:, 0] = counts
    indirect[:, 1] = instances
    indirect[:, 2] = res.start[rows]
    return Frame(indirect, draws, clouds, int(counts.sum(dtype=np.int64)), n)
