"""Frustum planes and the per-frame, per-cloud camera parameters, all relative to the eyes.

Plane test. Planes are extracted from ``A = P @ V @ M @ T(r)`` by Gribb-Hartmann (sums and
differences of A's rows): ``w+x, w-x, w+y, w-y`` and, for the depth planes, ``w+z, w-z`` when the
projection maps depth to [-w, w] (OpenGL default) or ``z, w-z`` when it maps to [0, w]
(glClipControl ZERO_TO_ONE, reverse-Z included: near and far just swap). A point q is inside the
frustum iff every plane gives ``n.q + d >= 0``. A box (centre c, half extent h) is *outside* iff
some plane gives ``n.c + d + |n|.h < 0``, i.e. all eight corners lie behind that one plane;
that is exactly the brute-force corner test, so culling never rejects a box that a corner test
would keep. A box outside both eyes is never selected (the union of the two frusta).

Precision. ``T(r)`` translates by the cloud-space point ``r`` between the eyes, so node centres
enter as ``c - r`` (float64 differences of nearby numbers) and the plane offsets stay small: at
UTM scale (5e6 m) the test keeps sub-micrometre accuracy, where planes of ``P @ V @ M`` alone
would carry offsets of 1e6 and products of 1e13 with float64 ulps of a millimetre.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from services.lod.types import CloudView, Eye


def planes_from_clip(clip: np.ndarray, depth_range: str = "neg_one_to_one") -> np.ndarray:
    """(6, 4) planes (a, b, c, d), inward normals of unit length, of the clip matrix ``clip``.

    Order: left, right, bottom, top, near-or-far for the two depth planes. A plane whose normal
    vanishes (an infinite far plane: ``w - z`` is a positive constant) is kept as ``(0,0,0,1)``,
    which passes everything; one that is a negative constant would cull everything.
    """
    r0, r1, r2, r3 = (np.asarray(clip, dtype=np.float64)[i] for i in range(4))
    if depth_range == "neg_one_to_one":
        zlo = r3 + r2
    elif depth_range == "zero_to_one":
        zlo = r2
    else:
        raise ValueError(f"unknown depth range {depth_range!r}")
    planes = np.stack([r3 + r0, r3 - r0, r3 + r1, r3 - r1, zlo, r3 - r2])
    norms = np.linalg.norm(planes[:, :3], axis=1)
    out = np.empty_like(planes)
    for k in range(6):
        if norms[k] > 0.0:
            out[k] = planes[k] / norms[k]
        else:  # constant plane: all-pass or all-fail
            out[k] = (0.0, 0.0, 0.0, 1.0 if planes[k, 3] >= 0.0 else -1.0)
    return out


def box_outside(planes: np.ndarray, center: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Vectorised reference test: (n,) bool, True where the box lies wholly behind some plane."""
    s = center @ planes[:, :3].T + planes[:, 3] + np.abs(half) @ np.abs(planes[:, :3]).T
    return np.any(s < 0.0, axis=1)


def translation(t: np.ndarray) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = t
    return m


@dataclass(frozen=True, eq=False)
class FrameParams:
    """Per-frame camera arrays for the traversal kernel, indexed [cloud, eye, ...]."""

    ref: np.ndarray        # (C, 3) cloud-space reference point (midpoint of the eyes)
    planes: np.ndarray     # (C, E, 6, 4) planes in cloud space relative to ref
    eye_rel: np.ndarray    # (C, E, 3) each eye in cloud space relative to ref
    lin: np.ndarray        # (C, E, 3, 3) linear part of V @ M: cloud-space vectors -> view space
    scale: np.ndarray      # (C, E) largest singular value of lin (sphere radius cloud -> view)
    focal_px: np.ndarray   # (E,) pixels per unit tangent


def frame_params(clouds: tuple[CloudView, ...], eyes: tuple[Eye, ...]) -> FrameParams:
    """Build the per-frame arrays; cost is O(clouds x eyes) small matrix ops, no per-node work."""
    C, E = len(clouds), len(eyes)
    ref = np.zeros((C, 3))
    planes = np.zeros((C, E, 6, 4))
    eye_rel = np.zeros((C, E, 3))
    lin = np.zeros((C, E, 3, 3))
    scale = np.zeros((C, E))
    focal = np.array([e.focal_px for e in eyes], dtype=np.float64)
    for ci, cloud in enumerate(clouds):
        vms = [eye.view @ cloud.model for eye in eyes]
        # Eye positions in cloud space: inverse of V @ M applied to the view-space origin.
        eye_pos = np.array([np.linalg.solve(vm, np.array([0.0, 0.0, 0.0, 1.0])) for vm in vms])
        eye_pos = eye_pos[:, :3] / eye_pos[:, 3:4]
        r = eye_pos.mean(axis=0)
        ref[ci] = r
        tr = translation(r)
        for ei, (eye, vm) in enumerate(zip(eyes, vms)):
            planes[ci, ei] = planes_from_clip(eye.proj @ (vm @ tr), eye.depth_range)
            eye_rel[ci, ei] = eye_pos[ei] - r
            lin[ci, ei] = vm[:3, :3]
            scale[ci, ei] = np.linalg.norm(vm[:3, :3], 2)
    return FrameParams(ref, planes, eye_rel, lin, scale, focal)
