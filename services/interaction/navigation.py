"""The desktop view's navigation as rig moves, the way Potree and CloudCompare move: orbit about a
point, pan, zoom to the cursor, fly, fit everything in view, and a top view.

Pure functions of render's last ``pose`` (the head, the eye's view, its tangents and image size):
the interaction service decides what the cursor points at (a data point along its ray, the
orbit's pivot) and publishes what these return; render applies the move to the rig in the next
frame (:func:`services.render.viewer.rig_navigate`). Cursor positions are pixels of the image
from its top left corner, as the desktop backend sends them. The pose is a frame old when a move
arrives: every move here is relative (a turn about a fixed point, a translation), so that frame
shifts nothing but the move's direction by a frame's worth of turning.
"""

from __future__ import annotations

import math

import numpy as np

from protocol import messages as M

ORBIT_DEG_PER_PX = 0.3  # a drag across 600 px turns half way round
ZOOM_STEP = 0.8  # one wheel step brings the view 20 % closer to what is under the cursor
FLY_EXTENT_PER_S = 0.2  # fly speed: a fifth of the scene's extent per second
FIT_MARGIN = 1.15  # fit and top view leave this much room around the scene


def head_of(pose: M.Pose) -> np.ndarray:
    if pose is None:
        raise ValueError("no pose from render yet: cannot navigate.")
    return np.asarray(pose.head, np.float64).reshape(4, 4)


def cursor_ray(pose: M.Pose, x: float, y: float) -> tuple[np.ndarray, np.ndarray]:
    """The scene ray (eye position, unit direction) through the pixel (x, y) of eye 0's image."""
    if pose is None:
        raise ValueError("no pose from render yet: cannot aim at the cursor.")
    eye = np.linalg.inv(np.asarray(pose.views[0], np.float64).reshape(4, 4))
    l, r, b, t = (float(v) for v in pose.tangents[0])
    u = (float(x) + 0.5) / max(pose.width, 1)
    v = 1.0 - (float(y) + 0.5) / max(pose.height, 1)
    d = eye[:3, :3] @ np.array([l + u * (r - l), b + v * (t - b), -1.0])
    return eye[:3, 3].copy(), d / np.linalg.norm(d)


def orbit(dx: float, dy: float, pivot) -> M.RigMove:
    """A drag of (dx, dy) pixels: the scene turns with the cursor about ``pivot`` (right: it turns
    to the right, down: the view rises over it)."""
    return M.RigMove(
        yaw=-float(dx) * ORBIT_DEG_PER_PX,
        pitch=-float(dy) * ORBIT_DEG_PER_PX,
        pivot=[float(v) for v in np.asarray(pivot, np.float64).reshape(3)],
    )


def pan(pose: M.Pose, dx: float, dy: float, depth: float) -> M.RigMove:
    """A drag of (dx, dy) pixels: what lies ``depth`` scene units ahead follows the cursor."""
    head = head_of(pose)
    _, _, b, t = (float(v) for v in pose.tangents[0])
    per_px = float(depth) * (t - b) / max(pose.height, 1)
    move = (-float(dx) * head[:3, 0] + float(dy) * head[:3, 1]) * per_px
    return M.RigMove(translate=move.tolist())


def zoom(pose: M.Pose, x: float, y: float, steps: float, distance: float) -> M.RigMove:
    """``steps`` wheel steps (up: in) towards what lies ``distance`` along the cursor's ray."""
    _, d = cursor_ray(pose, x, y)
    return M.RigMove(translate=(d * float(distance) * (1.0 - ZOOM_STEP ** float(steps))).tolist())


def fly(pose: M.Pose, move, seconds: float, extent: float) -> M.RigMove:
    """Held fly keys: (right, forward, up) for ``seconds``; forward is where the view looks, up is
    the scene's vertical; the speed is FLY_EXTENT_PER_S of the scene's ``extent``."""
    head = head_of(pose)
    r, f, u = (float(v) for v in move)
    way = r * head[:3, 0] - f * head[:3, 2] + u * np.array([0.0, 0.0, 1.0])
    return M.RigMove(translate=(way * FLY_EXTENT_PER_S * float(extent) * float(seconds)).tolist())


def look_from(eye, forward, up_hint) -> np.ndarray:
    """Head-to-scene looking along ``forward`` from ``eye`` (OpenGL camera: x right, y up, -z ahead)."""
    f = np.asarray(forward, np.float64)
    f = f / np.linalg.norm(f)
    right = np.cross(f, np.asarray(up_hint, np.float64))
    if np.linalg.norm(right) < 1e-9:
        right = np.cross(f, [0.0, 1.0, 0.0])
    right /= np.linalg.norm(right)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = right, np.cross(right, f), -f, np.asarray(eye, np.float64)
    return m


def _half_fov(pose: M.Pose) -> tuple[float, float]:
    l, r, b, t = (abs(float(v)) for v in pose.tangents[0])
    return min(l, r), min(b, t)  # tangents of the narrower half


def fit(pose: M.Pose, lo, hi) -> M.RigMove:
    """Everything (the scene box ``lo``..``hi``) in view, looking the way the view looks now."""
    head = head_of(pose)
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    centre, radius = (lo + hi) / 2, max(float(np.linalg.norm(hi - lo)) / 2, 1e-6)
    tx, ty = _half_fov(pose)
    d = FIT_MARGIN * radius / math.sin(math.atan(min(tx, ty)))
    f = -head[:3, 2]
    return M.RigMove(place=look_from(centre - d * f, f, head[:3, 1]).ravel().tolist())


def top(pose: M.Pose, lo, hi) -> M.RigMove:
    """Straight down on the scene box, north (+y) up, its whole footprint in view."""
    head_of(pose)
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    centre = (lo + hi) / 2
    tx, ty = _half_fov(pose)
    d = FIT_MARGIN * max((hi[0] - lo[0]) / 2 / tx, (hi[1] - lo[1]) / 2 / ty, 1e-6)
    eye = [centre[0], centre[1], hi[2] + d]
    return M.RigMove(place=look_from(eye, [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]).ravel().tolist())


def in_view(pose: M.Pose, p) -> bool:
    """Whether the scene point ``p`` lies in front of eye 0 and inside its image."""
    v = np.asarray(pose.views[0], np.float64).reshape(4, 4)
    e = v[:3, :3] @ np.asarray(p, np.float64) + v[:3, 3]
    if e[2] >= 0:
        return False
    l, r, b, t = (float(x) for x in pose.tangents[0])
    return l <= e[0] / -e[2] <= r and b <= e[1] / -e[2] <= t


class Navigator:
    """What the desktop view's drags and wheel steps are about, and the moves they make.

    ``hit(origin, direction)`` is the first data point along a scene ray (or None); without one a
    move aims at the point of the ray as far away as the scene's centre. The orbit's pivot is the
    last picked point while it is in view, else the data point at the centre of the view, and it
    holds for the whole drag; a pan moves what lies under the cursor where the drag began."""

    def __init__(self, lo, hi, hit):
        self.lo, self.hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
        self.extent = max(float(np.max(self.hi - self.lo)), 1e-6)
        self.hit = hit
        self.picked: np.ndarray | None = None  # scene position of the last pick
        self.anchor: np.ndarray | None = None  # what the drag going on is about
        self._zoomed = (-1, 0.0)  # (pose frame, distance zoomed since): several steps on one pose

    def target(self, pose: M.Pose, x: float, y: float) -> np.ndarray:
        o, d = cursor_ray(pose, x, y)
        p = self.hit(o, d)
        if p is not None:
            return np.asarray(p, np.float64)
        centre = (self.lo + self.hi) / 2
        return o + d * max(float(np.linalg.norm(centre - o)), 0.01 * self.extent)

    def press(self, pose: M.Pose, what: str, held: bool, x: float, y: float) -> None:
        if not held:
            self.anchor = None
        elif what == "orbit":
            use_pick = self.picked is not None and in_view(pose, self.picked)
            self.anchor = self.picked if use_pick else self.target(pose, pose.width / 2, pose.height / 2)
        else:
            self.anchor = self.target(pose, x, y)

    def act(self, name: str, pose: M.Pose, a: dict) -> M.RigMove | None:
        """The rig move of a navigation intent (``drag``, ``orbit``, ``pan``, ``zoom``, ``fly``,
        ``fit``, ``top``); None for a button that starts or ends a drag."""
        if pose is None:
            raise ValueError("no pose from render yet: cannot navigate.")
        if name == "drag":
            self.press(pose, a["what"], bool(a["held"]), a["x"], a["y"])
            return None
        if name in ("orbit", "pan"):
            if self.anchor is None:  # the press was lost: the drag starts here
                self.press(pose, name, True, a["x"] - a["dx"], a["y"] - a["dy"])
            if name == "orbit":
                return orbit(a["dx"], a["dy"], self.anchor)
            head = head_of(pose)
            depth = max(float(np.dot(self.anchor - head[:3, 3], -head[:3, 2])), 1e-3 * self.extent)
            return pan(pose, a["dx"], a["dy"], depth)
        if name == "zoom":
            eye = head_of(pose)[:3, 3]
            distance = float(np.linalg.norm(self.target(pose, a["x"], a["y"]) - eye))
            frame, done = self._zoomed
            done = done if frame == pose.frame else 0.0  # the view has not moved yet for earlier steps
            distance = max(distance - done, 1e-3 * self.extent)
            move = zoom(pose, a["x"], a["y"], a["steps"], distance)
            self._zoomed = (pose.frame, done + distance * (1.0 - ZOOM_STEP ** float(a["steps"])))
            return move
        if name == "fly":
            return fly(pose, a["move"], a["seconds"], self.extent)
        if name == "fit":
            return fit(pose, self.lo, self.hi)
        if name == "top":
            return top(pose, self.lo, self.hi)
        raise ValueError(f"unknown navigation {name!r}")
