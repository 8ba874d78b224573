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

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from services.lod.types import CloudView, Eye

#: Gribb-Hartmann row weights: plane k = sum_i W[k, i] * row_i of the clip matrix.
_W = {
    "neg_one_to_one": np.array(
        [[1, 0, 0, 1], [-1, 0, 0, 1], [0, 1, 0, 1], [0, -1, 0, 1], [0, 0, 1, 1], [0, 0, -1, 1]], float
    ),
    "zero_to_one": np.array(
        [[1, 0, 0, 1], [-1, 0, 0, 1], [0, 1, 0, 1], [0, -1, 0, 1], [0, 0, 1, 0], [0, 0, -1, 1]], float
    ),
}


def _normalise(planes: np.ndarray) -> np.ndarray:
    """Unit normals; a plane whose normal vanishes (an infinite far plane: ``w - z`` is a positive
    constant) becomes ``(0,0,0,+-1)``: all-pass, or all-fail for a negative constant."""
    norms = np.linalg.norm(planes[..., :3], axis=-1, keepdims=True)
    const = np.zeros_like(planes)
    const[..., 3] = np.where(planes[..., 3] >= 0.0, 1.0, -1.0)
    return np.where(norms > 0.0, planes / np.where(norms > 0.0, norms, 1.0), const)


def planes_from_clip(clip: np.ndarray, depth_range: str = "neg_one_to_one") -> np.ndarray:
    """(6, 4) planes (a, b, c, d), inward unit normals, of the clip matrix ``clip``.

    Order: left, right, bottom, top, then the two depth planes (``w+z`` or ``z``, and ``w-z``).
    """
    if depth_range not in _W:
        raise ValueError(f"unknown depth range {depth_range!r}")
    return _normalise(_W[depth_range] @ np.asarray(clip, dtype=np.float64))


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

    ref: np.ndarray  # (C, 3) cloud-space reference point (midpoint of the eyes)
    planes: np.ndarray  # (C, E, 6, 4) planes in cloud space relative to ref
    eye_rel: np.ndarray  # (C, E, 3) each eye in cloud space relative to ref
    lin: np.ndarray  # (C, E, 3, 3) linear part of V @ M: cloud-space vectors -> view space
    scale: np.ndarray  # (C, E) largest singular value of lin (sphere radius cloud -> view)
    focal_px: np.ndarray  # (E,) pixels per unit tangent


@njit(cache=True, nogil=True)
def _mul4(a, b, out):
    for i in range(4):
        for j in range(4):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j] + a[i, 3] * b[3, j]


@njit(cache=True, nogil=True)
def _largest_singular(r):
    """Largest singular value of a 3x3 matrix: sqrt of the top eigenvalue of r^T r (closed form)."""
    a = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            a[i, j] = r[0, i] * r[0, j] + r[1, i] * r[1, j] + r[2, i] * r[2, j]
    p1 = a[0, 1] ** 2 + a[0, 2] ** 2 + a[1, 2] ** 2
    if p1 == 0.0:
        return math.sqrt(max(a[0, 0], a[1, 1], a[2, 2]))
    q = (a[0, 0] + a[1, 1] + a[2, 2]) / 3.0
    p = math.sqrt(((a[0, 0] - q) ** 2 + (a[1, 1] - q) ** 2 + (a[2, 2] - q) ** 2 + 2.0 * p1) / 6.0)
    if p == 0.0:
        return math.sqrt(max(q, 0.0))
    b = (a - q * np.eye(3)) / p
    det = (
        b[0, 0] * (b[1, 1] * b[2, 2] - b[1, 2] * b[2, 1])
        - b[0, 1] * (b[1, 0] * b[2, 2] - b[1, 2] * b[2, 0])
        + b[0, 2] * (b[1, 0] * b[2, 1] - b[1, 1] * b[2, 0])
    )
    phi = math.acos(min(max(det / 2.0, -1.0), 1.0)) / 3.0
    return math.sqrt(max(q + 2.0 * p * math.cos(phi), 0.0))


@njit(cache=True, nogil=True)
def _frame_kernel(views, projs, weights, models, ref, planes, eye_rel, lin, scale):
    n_eyes = views.shape[0]
    vm = np.empty((n_eyes, 4, 4))
    pos = np.empty((n_eyes, 3))
    vmt = np.empty((4, 4))
    clip = np.empty((4, 4))
    for c in range(models.shape[0]):
        for e in range(n_eyes):
            _mul4(views[e], models[c], vm[e])
            r = vm[e]
            # the eye in cloud space solves R p = -t (V @ M is affine): Cramer's rule
            det = (
                r[0, 0] * (r[1, 1] * r[2, 2] - r[1, 2] * r[2, 1])
                - r[0, 1] * (r[1, 0] * r[2, 2] - r[1, 2] * r[2, 0])
                + r[0, 2] * (r[1, 0] * r[2, 1] - r[1, 1] * r[2, 0])
            )
            for k in range(3):
                m = r[:3, :3].copy()
                m[0, k], m[1, k], m[2, k] = -r[0, 3], -r[1, 3], -r[2, 3]
                dk = (
                    m[0, 0] * (m[1, 1] * m[2, 2] - m[1, 2] * m[2, 1])
                    - m[0, 1] * (m[1, 0] * m[2, 2] - m[1, 2] * m[2, 0])
                    + m[0, 2] * (m[1, 0] * m[2, 1] - m[1, 1] * m[2, 0])
                )
                pos[e, k] = dk / det
        for k in range(3):
            acc = 0.0
            for e in range(n_eyes):
                acc += pos[e, k]
            ref[c, k] = acc / n_eyes
        for e in range(n_eyes):
            r = vm[e]
            vmt[:, :] = r
            for i in range(4):  # V @ M @ T(ref): translation column absorbs ref
                vmt[i, 3] = r[i, 0] * ref[c, 0] + r[i, 1] * ref[c, 1] + r[i, 2] * ref[c, 2] + r[i, 3]
            _mul4(projs[e], vmt, clip)
            for k in range(6):
                for j in range(4):
                    planes[c, e, k, j] = (
                        weights[e, k, 0] * clip[0, j]
                        + weights[e, k, 1] * clip[1, j]
                        + weights[e, k, 2] * clip[2, j]
                        + weights[e, k, 3] * clip[3, j]
                    )
                nrm = math.sqrt(planes[c, e, k, 0] ** 2 + planes[c, e, k, 1] ** 2 + planes[c, e, k, 2] ** 2)
                if nrm > 0.0:
                    for j in range(4):
                        planes[c, e, k, j] /= nrm
                else:  # constant plane (infinite far): all-pass or all-fail
                    d = planes[c, e, k, 3]
                    planes[c, e, k, 0] = 0.0
                    planes[c, e, k, 1] = 0.0
                    planes[c, e, k, 2] = 0.0
                    planes[c, e, k, 3] = 1.0 if d >= 0.0 else -1.0
            for k in range(3):
                eye_rel[c, e, k] = pos[e, k] - ref[c, k]
                for j in range(3):
                    lin[c, e, k, j] = r[k, j]
            scale[c, e] = _largest_singular(r[:3, :3])


def frame_params(clouds: tuple[CloudView, ...], eyes: tuple[Eye, ...]) -> FrameParams:
    """Build the per-frame arrays: O(clouds x eyes) 4x4 work in one compiled call (~10 us; the
    same in numpy costs ~150 us of call overhead, a quarter of a whole selection)."""
    C, E = len(clouds), len(eyes)
    views = np.array([e.view for e in eyes])  # np.array: 4x cheaper than np.stack here
    projs = np.array([e.proj for e in eyes])
    weights = np.array([_W[e.depth_range] for e in eyes])
    models = np.array([c.model for c in clouds]) if C else np.zeros((0, 4, 4))
    ref = np.empty((C, 3))
    planes = np.empty((C, E, 6, 4))
    eye_rel = np.empty((C, E, 3))
    lin = np.empty((C, E, 3, 3))
    scale = np.empty((C, E))
    _frame_kernel(views, projs, weights, models, ref, planes, eye_rel, lin, scale)
    focal = np.array([e.focal_px for e in eyes], dtype=np.float64)
    return FrameParams(ref, planes, eye_rel, lin, scale, focal)


def frame_params_numpy(clouds: tuple[CloudView, ...], eyes: tuple[Eye, ...]) -> FrameParams:
    """The same in numpy: the readable reference the compiled version is tested against."""
    C, E = len(clouds), len(eyes)
    views = np.stack([e.view for e in eyes])
    projs = np.stack([e.proj for e in eyes])
    weights = np.stack([_W[e.depth_range] for e in eyes])
    ref = np.zeros((C, 3))
    planes = np.zeros((C, E, 6, 4))
    eye_rel = np.zeros((C, E, 3))
    lin = np.zeros((C, E, 3, 3))
    scale = np.zeros((C, E))
    for ci, cloud in enumerate(clouds):
        vm = views @ cloud.model
        eye_pos = np.linalg.solve(vm[:, :3, :3], -vm[:, :3, 3:4])[..., 0]
        r = eye_pos.mean(axis=0)
        ref[ci] = r
        planes[ci] = _normalise(weights @ (projs @ (vm @ translation(r))))
        eye_rel[ci] = eye_pos - r
        lin[ci] = vm[:, :3, :3]
        scale[ci] = np.linalg.norm(vm[:, :3, :3], 2, axis=(1, 2))
    return FrameParams(ref, planes, eye_rel, lin, scale, np.array([e.focal_px for e in eyes]))
