"""Head paths for the simulated HMD: scripted over the scene's box, or replayed from a file.

A path maps seconds since it started to a head pose ``(position, yaw_deg, pitch_deg)`` in scene
coordinates (z up). Built-ins are derived from the scene's bounding box so they fly over whatever
data is loaded: ``orbit`` (circle around the centre, looking at it), ``flyover`` (a straight pass
across the long axis, looking ahead and down), ``overview`` (static, from the south, above).
A file path (JSON list of ``{"t", "position", "yaw", "pitch"}`` or CSV ``t,x,y,z,yaw,pitch``) is
replayed with linear interpolation, so a head path recorded on a real headset replays exactly.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from protocol.camera import EYE_NEAR
from protocol.head_path import BUILTIN, check_rows, read_rows
from services.render.hmd.optics import look_at_angles

HeadPose = tuple  # (position ndarray(3), yaw_deg, pitch_deg)

#: the smallest extent a path frames: a cloud with no extent (one point, all points equal) or a
#: tiny one is viewed as if it were this wide, so the head starts about a metre away from it, 24
#: near planes, instead of on it, where the near plane clips it away
MIN_FRAMED_EXTENT = 20 * EYE_NEAR


@dataclass(frozen=True)
class Path_:
    name: str
    duration: float  # seconds of one pass (inf for static)
    at: Callable[[float], HeadPose]


def _box(scene: dict):
    lo = np.asarray(scene.get("bbox_min", (-10, -10, 0)), np.float64)
    hi = np.asarray(scene.get("bbox_max", (10, 10, 5)), np.float64)
    c = (lo + hi) / 2
    ext = float(np.max(hi - lo))
    if ext < MIN_FRAMED_EXTENT:
        half = MIN_FRAMED_EXTENT / 2
        lo, hi = np.minimum(lo, c - half), np.maximum(hi, c + half)
        ext = MIN_FRAMED_EXTENT
    return lo, hi, c, ext


def overview_pose(scene: dict) -> HeadPose:
    lo, hi, c, ext = _box(scene)
    eye = np.array([c[0], lo[1] - 0.35 * ext, hi[2] + 0.35 * ext])
    yaw, pitch = look_at_angles(eye, c)
    return eye, yaw, pitch


def builtin(name: str, scene: dict) -> Path_:
    lo, hi, c, ext = _box(scene)
    if name == "overview":
        pose = overview_pose(scene)
        return Path_(name, math.inf, lambda t: pose)
    if name == "orbit":
        radius, height, period = 0.75 * ext, hi[2] + 0.3 * ext, 20.0

        def orbit(t: float) -> HeadPose:
            a = 2 * math.pi * t / period - math.pi / 2
            eye = np.array([c[0] + radius * math.cos(a), c[1] + radius * math.sin(a), height])
            yaw, pitch = look_at_angles(eye, c)
            return eye, yaw, pitch

        return Path_(name, period, orbit)
    if name == "flyover":
        axis = 0 if (hi[0] - lo[0]) >= (hi[1] - lo[1]) else 1
        start, end = c.copy(), c.copy()
        start[axis], end[axis] = lo[axis] - 0.1 * ext, hi[axis] + 0.1 * ext
        height = hi[2] + 0.12 * ext
        start[2] = end[2] = height
        duration = 12.0
        yaw = -90.0 if axis == 0 else 0.0

        def fly(t: float) -> HeadPose:
            f = min(max(t / duration, 0.0), 1.0)
            return start + (end - start) * f, yaw, -30.0

        return Path_(name, duration, fly)
    raise KeyError(name)


def from_rows(name: str, rows) -> Path_:
    """A path that replays ``rows`` (t, x, y, z, yaw, pitch) with linear interpolation."""
    a = np.asarray(sorted(check_rows(rows, name)), np.float64)
    t0 = a[0, 0]

    def at(t: float) -> HeadPose:
        tt = t + t0
        v = [np.interp(tt, a[:, 0], a[:, i]) for i in range(1, 6)]
        return np.array(v[:3]), v[3], v[4]

    return Path_(name, float(a[-1, 0] - t0), at)


def from_file(path: str | Path) -> Path_:
    return from_rows(Path(path).name, read_rows(path))


def resolve(spec: str, scene: dict, keys=None) -> Path_:
    """The path ``spec`` names (a built-in or a file), or the poses ``keys`` under that name."""
    if keys is not None:
        return from_rows(spec, keys)
    if spec in BUILTIN:
        return builtin(spec, scene)
    if Path(spec).is_file():
        return from_file(spec)
    raise ValueError(f"unknown head path {spec!r}: use one of {', '.join(BUILTIN)} or a JSON/CSV file.")
