"""Headset optics as numbers: per-eye resolution, projection tangents, eye offsets, hidden area.

The simulated HMD uses the HTC Vive's published/queried values (OpenVR ``GetProjectionRaw`` on a
Vive reports roughly left -1.396, right 1.244, top/bottom +-1.47 tangents for the left eye, the
right eye mirrored; panels 1080x1200 per eye; 90 Hz; default IPD 63 mm). The asymmetric frustum
matters: the lens centre is not the image centre, and lod must cull with the same frustum.

The hidden-area mesh is what OpenVR's ``GetHiddenAreaMesh`` returns on a real headset: triangles
(in NDC here) covering the screen outside the lens' visible circle. We build it as a ring between
an ellipse (a circle of ``visible_tan`` in tangent space, centred on the optical axis) and the
screen rectangle, corners included, so the mask covers everything outside the circle.

Matrices follow the column-vector convention (``clip = P @ V @ p``), float64, numpy row-major.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from protocol.camera import EYE_NEAR, projection_from_tangents


@dataclass(frozen=True)
class Optics:
    name: str
    width: int  # native per-eye pixels
    height: int
    hz: float
    ipd: float  # metres
    tangents: tuple  # per eye (left, right, bottom, top) tangents
    visible_tan: float  # radius of the lens' visible circle, tangent units

    def eye_size(self, scale: float) -> tuple[int, int]:
        return max(16, int(round(self.width * scale))), max(16, int(round(self.height * scale)))


VIVE = Optics(
    name="HTC Vive (simulated)",
    width=1080,
    height=1200,
    hz=90.0,
    ipd=0.063,
    tangents=((-1.3963, 1.2443, -1.4703, 1.4690), (-1.2443, 1.3963, -1.4703, 1.4690)),
    visible_tan=1.52,
)


def projection(tangents, near: float = EYE_NEAR, far: float = 1.0e6) -> np.ndarray:
    """OpenGL (depth -1..1) projection of an asymmetric frustum given by its edge tangents."""
    return projection_from_tangents(tuple(tangents), near, far, "neg_one_to_one")


def eye_offset(eye: int, ipd: float) -> np.ndarray:
    """Eye-to-head: the eyes sit at -ipd/2 (left) and +ipd/2 (right) on the head's x axis."""
    m = np.eye(4)
    m[0, 3] = (-0.5 if eye == 0 else 0.5) * ipd
    return m


def head_matrix(position, yaw_deg: float, pitch_deg: float) -> np.ndarray:
    """Head-to-scene for a z-up scene: yaw 0 looks along +y (positive turns left), pitch up > 0.

    The head frame is OpenGL's camera frame: x right, y up, looking down -z.
    """
    yaw, pitch = math.radians(yaw_deg), math.radians(pitch_deg)
    fwd = np.array([-math.sin(yaw) * math.cos(pitch), math.cos(yaw) * math.cos(pitch), math.sin(pitch)])
    right = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    up = np.cross(right, fwd)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = right, up, -fwd, np.asarray(position, np.float64)
    return m


def look_at_angles(eye, target) -> tuple[float, float]:
    """(yaw, pitch) in degrees that look from ``eye`` at ``target`` (see :func:`head_matrix`)."""
    d = np.asarray(target, np.float64) - np.asarray(eye, np.float64)
    yaw = math.degrees(math.atan2(-d[0], d[1]))
    pitch = math.degrees(math.atan2(d[2], math.hypot(d[0], d[1])))
    return yaw, pitch


def hidden_area_mesh(tangents, visible_tan: float, segments: int = 48) -> np.ndarray:
    """(n, 2) float32 NDC vertices, three per triangle, covering the screen outside the lens circle."""
    l, r, b, t = tangents
    cx, cy = -(r + l) / (r - l), -(t + b) / (t - b)  # optical axis in NDC
    rx, ry = visible_tan * 2.0 / (r - l), visible_tan * 2.0 / (t - b)
    corners = [math.atan2(sy - cy, sx - cx) for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1))]
    angles = sorted(set([2 * math.pi * i / segments - math.pi for i in range(segments)] + corners))
    angles.append(angles[0] + 2 * math.pi)

    def boundary(a: float) -> tuple[float, float, float]:
        dx, dy = math.cos(a), math.sin(a)
        s = min(
            ((1 if dx > 0 else -1) - cx) / dx if abs(dx) > 1e-12 else math.inf,
            ((1 if dy > 0 else -1) - cy) / dy if abs(dy) > 1e-12 else math.inf,
        )
        return cx + dx * s, cy + dy * s, s

    tris = []
    for a0, a1 in zip(angles[:-1], angles[1:]):
        pts = []
        for a in (a0, a1):
            ox, oy, s = boundary(a)
            # inner point on the ellipse, clamped to the boundary where the circle leaves the screen
            e = 1.0 / math.hypot(math.cos(a) / rx, math.sin(a) / ry)
            e = min(e, s)
            pts.append(((cx + math.cos(a) * e, cy + math.sin(a) * e), (ox, oy)))
        (i0, o0), (i1, o1) = pts
        tris += [i0, o0, o1, i0, o1, i1]
    return np.asarray(tris, np.float32)


def hidden_fraction(mesh: np.ndarray) -> float:
    """Share of the screen (NDC area 4) the mesh covers."""
    v = mesh.reshape(-1, 3, 2).astype(np.float64)
    a = 0.5 * np.abs(
        (v[:, 1, 0] - v[:, 0, 0]) * (v[:, 2, 1] - v[:, 0, 1]) - (v[:, 2, 0] - v[:, 0, 0]) * (v[:, 1, 1] - v[:, 0, 1])
    )
    return float(a.sum() / 4.0)
