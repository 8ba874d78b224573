"""Per-frame CPU work, vectorised: draw list -> indirect commands + per-draw records.

This is the whole CPU cost of a frame that depends on the node count, so it is numpy only: one
key -> row gather, one float64 matmul of all node origins per cloud (both eyes at once), an
order check (and a sort only when the list is not front to back already), and a few column
writes into the two byte buffers for the GPU. Float64 matters here: node origins are world (UTM)
coordinates, and only ``view @ model @ origin`` - a small eye-space vector - is cast to float32,
so the GPU never sees a large number.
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


def eye_matrices(res: Residency, views: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Per cloud: (c, 6, 4) float64 rows of view @ model for both eyes, and the GPU cloud records."""
    vs = [np.asarray(v, np.float64) for v in views]
    vs = (vs + vs)[:2]
    models = res.models or [np.eye(4)]
    vm = np.empty((len(models), 6, 4), np.float64)
    clouds = np.zeros((len(models), CLOUD_FLOATS), np.float32)
    for c, model in enumerate(models):
        for e, v in enumerate(vs):
            m = v @ model
            vm[c, 3 * e:3 * e + 3] = m[:3]
            rot = np.eye(4)
            rot[:3, :3] = m[:3, :3]
            clouds[c, 16 * e:16 * e + 16] = rot.T.reshape(16)        # column-major for GLSL
        clouds[c, 32:35] = model[2, :3]
    return vm, clouds


def build_frame(res: Residency, keys: np.ndarray, sizes: np.ndarray, views: list[np.ndarray],
                instances: int, front_to_back: bool) -> Frame:
    """Assemble one frame's GPU inputs for the resident subset of ``keys`` (in the given order)."""
    keys = np.asarray(keys, np.int64)
    sizes = np.asarray(sizes, np.float32)
    rows, hit = res.rows_of(keys)
    if not hit.all():
        rows, sizes = rows[hit], sizes[hit]
    n = len(rows)
    vm, clouds = eye_matrices(res, views)
    rec = res.record[rows]                                           # one gather per frame
    origin = rec[:, 0:3]
    if len(vm) == 1:
        t = origin @ vm[0, :, :3].T + vm[0, :, 3]                    # (n, 6): both eyes, float64
    else:
        cloud = rec[:, 5].astype(np.intp)
        t = np.einsum("nij,nj->ni", vm[cloud, :, :3], origin) + vm[cloud, :, 3]
    if front_to_back and n > 1:
        mid = (t[:, 0:3] + t[:, 3:6]).astype(np.float32)
        dist = np.einsum("ij,ij->i", mid, mid)
        if (np.diff(dist) < 0).any():                                # sort only when needed
            order = np.argsort(dist)
            rec, sizes, t = rec[order], sizes[order], t[order]
    draws = np.empty((n, DRAW_FLOATS), np.float32)
    draws[:, 0:3] = t[:, 0:3]
    draws[:, 3] = sizes
    draws[:, 4:7] = t[:, 3:6]
    draws[:, 7:11] = rec[:, 3:7]
    draws[:, 11] = 0.0
    indirect = np.zeros((n, INDIRECT_WORDS), np.uint32)
    indirect[:, 0] = rec[:, 7]
    indirect[:, 1] = instances
    indirect[:, 2] = rec[:, 8]
    points = int(rec[:, 7].sum())
    return Frame(indirect, draws, clouds, points, n)
