"""Cloud model transforms (paper section 3.4 (4): scale and rotate rendered clouds), pure float64.

A cloud's model matrix maps its own world coordinates (the dataset's, e.g. UTM metres) into the
scene frame (z up). The launcher's arrangement gives the initial one; every user transform is
composed on the scene side, about a pivot in scene coordinates (default: the cloud's box centre
as it is placed now), so the pivot stays where it is on screen:

    M' = T(p) @ R_z(angle) @ S(s) @ T(-p) @ M

Matrices are 4x4 float64, column-vector convention, 16 numbers row-major on the wire. Picking
undoes the model matrix (:func:`to_world`), so measurements stay in the cloud's own coordinates
whatever its placement.
"""

from __future__ import annotations

import math

import numpy as np


def as_matrix(m) -> np.ndarray:
    a = np.asarray(m, np.float64).reshape(4, 4)
    if not np.all(np.isfinite(a)) or not np.array_equal(a[3], [0.0, 0.0, 0.0, 1.0]):
        raise ValueError("a model matrix must be a finite affine 4x4 (last row 0 0 0 1).")
    if abs(np.linalg.det(a[:3, :3])) < 1e-300:
        raise ValueError("a model matrix must be invertible.")
    return a


def translation(t) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = np.asarray(t, np.float64).reshape(3)
    return m


def rotation(axis: str, degrees: float) -> np.ndarray:
    """Rotation about a scene axis (right-handed: positive turns x towards y for ``z``)."""
    a = math.radians(float(degrees))
    c, s = math.cos(a), math.sin(a)
    # exact quarter turns: 90 degrees four times is the identity, bit for bit
    if float(degrees) % 90.0 == 0.0:
        c, s = float(round(c)), float(round(s))
    m = np.eye(4)
    i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
    m[i, i], m[i, j], m[j, i], m[j, j] = c, -s, s, c
    return m


def scaling(s: float) -> np.ndarray:
    s = float(s)
    if not (math.isfinite(s) and s > 0.0):
        raise ValueError(f"scale must be a positive number, got {s}.")
    m = np.eye(4)
    m[0, 0] = m[1, 1] = m[2, 2] = s
    return m


def about(pivot, m: np.ndarray) -> np.ndarray:
    """``m`` applied about ``pivot`` (scene coordinates) instead of the origin."""
    p = np.asarray(pivot, np.float64).reshape(3)
    return translation(p) @ m @ translation(-p)


def centre(model: np.ndarray, bbox_min, bbox_max) -> np.ndarray:
    """The cloud's box centre in the scene, as the cloud is placed by ``model``."""
    c = (np.asarray(bbox_min, np.float64) + np.asarray(bbox_max, np.float64)) / 2.0
    return model[:3, :3] @ c + model[:3, 3]


def compose(model, *, scale: float | None = None, rotate: dict | None = None, pivot=None, bbox=None) -> np.ndarray:
    """The new model matrix: ``model`` scaled by ``scale`` and rotated by ``rotate``
    (``{"z": degrees, ...}``, applied x, y, z) about ``pivot`` (scene; default the box centre)."""
    m = as_matrix(model)
    if pivot is None:
        if bbox is None:
            raise ValueError("compose needs a pivot or the cloud's bounding box.")
        pivot = centre(m, *bbox)
    step = np.eye(4)
    if scale is not None:
        step = scaling(scale) @ step
    for axis in ("x", "y", "z"):
        deg = (rotate or {}).get(axis)
        if deg:
            step = rotation(axis, deg) @ step
    return about(pivot, step) @ m


def to_world(model: np.ndarray, p_scene) -> np.ndarray:
    """Scene point -> the cloud's own world coordinates (float64)."""
    m = as_matrix(model)
    return np.linalg.solve(m[:3, :3], np.asarray(p_scene, np.float64).reshape(3) - m[:3, 3])


def to_scene(model: np.ndarray, p_world) -> np.ndarray:
    m = np.asarray(model, np.float64).reshape(4, 4)
    return m[:3, :3] @ np.asarray(p_world, np.float64).reshape(3) + m[:3, 3]


def ray_to_world(model: np.ndarray, origin, direction) -> tuple[np.ndarray, np.ndarray, float]:
    """A scene ray in the cloud's world frame: (origin, unit direction, world units per scene unit
    along the ray). The last converts a scene-space radius to world units."""
    m = as_matrix(model)
    o = to_world(m, origin)
    d_scene = np.asarray(direction, np.float64).reshape(3)
    n = float(np.linalg.norm(d_scene))
    if not n > 0.0:
        raise ValueError("a ray needs a non-zero direction.")
    d = np.linalg.solve(m[:3, :3], d_scene / n)
    k = float(np.linalg.norm(d))
    return o, d / k, k


def uniform_scale(model: np.ndarray) -> float:
    """The model's (mean) scale factor: scene units per world unit."""
    return float(np.cbrt(abs(np.linalg.det(np.asarray(model, np.float64).reshape(4, 4)[:3, :3]))))
