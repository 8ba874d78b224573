"""The pipeline's eye matrices: reverse-Z projections, look-at views, a stand-in hidden-area mesh.

The HMD backends give per-eye view matrices and projection tangents; :func:`perspective` turns the
tangents into an infinite reverse-Z projection (clip depth 0..1 with glClipControl: near -> 1,
infinity -> 0), which spreads float depth precision evenly in log distance - what a scene spanning
centimetres to kilometres needs.
"""

from __future__ import annotations

import numpy as np


def perspective(fov_l: float, fov_r: float, fov_b: float, fov_t: float, near: float) -> np.ndarray:
    """Infinite reverse-Z projection from signed half-angle tangents (left/bottom negative).

    x, y as an OpenGL frustum; z_clip = near, w_clip = -z_eye, so depth = near / distance.
    For OpenVR do not pass GetProjectionRaw's (left, right, top, bottom) straight in (its top is
    the negative tangent of a y-down convention): convert them with
    :func:`services.render.hmd.openvr_hmd.tangents_from_raw` and pass the tangents it returns.
    """
    m = np.zeros((4, 4), np.float64)
    m[0, 0] = 2.0 / (fov_r - fov_l)
    m[0, 2] = (fov_r + fov_l) / (fov_r - fov_l)
    m[1, 1] = 2.0 / (fov_t - fov_b)
    m[1, 2] = (fov_t + fov_b) / (fov_t - fov_b)
    m[2, 3] = near
    m[3, 2] = -1.0
    return m


def near_of(proj: np.ndarray) -> float:
    return float(proj[2, 3])


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """World -> eye matrix (float64) looking from ``eye`` at ``target``."""
    eye, target, up = (np.asarray(v, np.float64) for v in (eye, target, up))
    f = target - eye
    f /= np.linalg.norm(f)
    s = np.cross(f, up)
    if np.linalg.norm(s) < 1e-9:
        s = np.cross(f, (0.0, 1.0, 0.0))
    s /= np.linalg.norm(s)
    u = np.cross(s, f)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = s, u, -f
    m[:3, 3] = -m[:3, :3] @ eye
    return m


def hidden_area_ring(radius: float = 1.0, segments: int = 32, center=(0.0, 0.0)) -> np.ndarray:
    """A stand-in hidden-area mesh: everything outside an ellipse of ``radius`` (NDC) as triangles.

    Real meshes come from OpenVR (GetHiddenAreaMesh) or the simulated headset; this one serves the
    tests and the benchmark. The outer ring lies at radius 3, beyond the NDC square.
    """
    a = np.linspace(0.0, 2 * np.pi, segments + 1)
    c = np.asarray(center, np.float64)
    inner = c + radius * np.stack([np.cos(a), np.sin(a)], 1)
    outer = c + 3.0 * np.stack([np.cos(a), np.sin(a)], 1)
    tris = []
    for i in range(segments):
        tris += [inner[i], outer[i], outer[i + 1], inner[i], outer[i + 1], inner[i + 1]]
    return np.asarray(tris, np.float32)
