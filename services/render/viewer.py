"""Where the viewer is: the rig (the viewer's place in the scene, moved by ``navigate`` actions)
on top of the HMD's head pose, the eye matrices that follow, and the view file that carries them
over a restart.

Why render owns the rig: the HMD gives the head in its own tracking space every frame, and the
scene the viewer walks through is that space moved by the rig, so the rig must apply to the very
pose the frame is drawn with, and to the controller rays and input events sent on from it. The
simulated and desktop heads also take poses and head paths from the API; setting one resets the
rig, so the viewer is exactly where the request says. A restarted render puts the viewer back
where the dead one left them (rig, pose or playing path), from the run directory.
"""

from __future__ import annotations

import json
import logging
import math
import os
import time

import numpy as np

from protocol import messages as M


def eye_views(hmd, head: np.ndarray, eyes: int = 2):
    """Per eye (two, or the one of a mono view): scene-to-eye view (float64), OpenGL projection, tangents."""
    views = [np.linalg.inv(head @ hmd.eye_to_head(e)) for e in range(eyes)]
    return views, [hmd.projection(e) for e in range(eyes)], [tuple(hmd.tangents(e)) for e in range(eyes)]


def _about(pivot, r3: np.ndarray) -> np.ndarray:
    """The 4x4 rotation ``r3`` about the point ``pivot``."""
    m = np.eye(4)
    m[:3, :3] = r3
    m[:3, 3] = pivot - r3 @ pivot
    return m


def _axis_angle(axis, rad: float) -> np.ndarray:
    a = np.asarray(axis, np.float64)
    a = a / np.linalg.norm(a)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(rad) * k + (1 - math.cos(rad)) * (k @ k)


def rig_navigate(rig: np.ndarray, move: M.RigMove, pivot=None, head=None) -> np.ndarray:
    """Apply a rig move: place the head, turn about z (yaw) and tilt (pitch) about ``move.pivot``,
    translate (scene units), then a reset.

    ``head`` is this frame's head in the scene (``rig @ hmd head``); each part moves it by
    multiplying the rig on the left, so the head is turned about the pivot with it. The turns
    are about the vertical through ``move.pivot``, else ``pivot`` (the head's position: a
    simulated or desktop head lives in scene coordinates, far from the rig's own origin), else
    the rig's translation. The tilt is about the head's horizontal (right) axis and stops with the
    view straight down or straight up, so the view never rolls over."""
    out = np.asarray(rig, np.float64).reshape(4, 4).copy()
    head = None if head is None else np.asarray(head, np.float64).reshape(4, 4)
    if move.place is not None and head is not None:
        place = np.asarray(move.place, np.float64).reshape(4, 4)
        out = place @ np.linalg.inv(head) @ out  # the same hmd head, now at ``place``
        head = place
    if move.pivot is not None:
        pivot = np.asarray(move.pivot, np.float64).reshape(3).copy()
    elif head is not None:
        pivot = head[:3, 3].copy()
    elif pivot is not None:
        pivot = np.asarray(pivot, np.float64).reshape(3).copy()
    else:
        pivot = out[:3, 3].copy()
    yaw = math.radians(move.yaw or 0.0)
    if yaw:
        r = _about(pivot, _axis_angle((0, 0, 1), yaw))
        out = r @ out
        head = None if head is None else r @ head
    if move.pitch and head is not None:
        fwd = -head[:3, 2]
        now = math.asin(max(-1.0, min(1.0, float(fwd[2]))))
        want = max(-math.pi / 2, min(math.pi / 2, now + math.radians(move.pitch)))
        if want != now:
            r = _about(pivot, _axis_angle(head[:3, 0], want - now))
            out = r @ out
    t = np.asarray(move.translate if move.translate is not None else (0, 0, 0), np.float64).reshape(3)
    out[:3, 3] += t
    if move.reset:
        out = np.eye(4)
    return out


#: in the run directory: where the viewer stands (rig, and the simulated head's pose or path),
#: so a restarted render puts the viewer back where the dead one left them
VIEW_FILE = "render_view.json"


def view_state(rig: np.ndarray, hmd, path: dict | None) -> dict:
    """The viewer's place as JSON: the rig, and for a simulated/desktop head its set pose or the
    path it plays (``path``: spec, speed, loop and the wall-clock time the path's t = 0 was)."""
    out: dict = {"rig": np.asarray(rig, np.float64).ravel().tolist()}
    if path is not None:
        out["path"] = dict(path)
    else:
        pose = getattr(hmd, "_pose", None)
        if pose is not None and getattr(hmd, "_path", None) is None:
            pos, yaw, pitch = pose
            out["pose"] = {
                "position": [float(v) for v in np.asarray(pos, np.float64).reshape(3)],
                "yaw": float(yaw),
                "pitch": float(pitch),
            }
    return out


def write_view(run_dir, state: dict) -> None:
    """Atomically (temp file + os.replace): a reader never sees half a file."""
    path = os.path.join(run_dir, VIEW_FILE)
    tmp = f"{path}.{os.getpid()}.tmp"
    with open(tmp, "w") as f:
        json.dump(state, f)
    os.replace(tmp, path)


def restore_view(run_dir, hmd, log=None) -> tuple[np.ndarray, dict | None]:
    """``(rig, path)`` from the view file, applying its pose or path to ``hmd``; the identity rig
    and no path when there is no file (the first start) or it does not read."""
    rig, path = np.eye(4), None
    try:
        with open(os.path.join(run_dir, VIEW_FILE)) as f:
            state = json.load(f)
    except FileNotFoundError:
        return rig, path
    except (OSError, ValueError) as exc:
        if log:
            log.warning("ignored the saved view: %s", exc)
        return rig, path
    try:
        r = np.asarray(state.get("rig", np.eye(4).ravel()), np.float64).reshape(4, 4)
        if not np.isfinite(r).all():
            raise ValueError("the saved rig is not finite")
        if hasattr(hmd, "set_pose"):
            if state.get("path"):
                p = state["path"]
                hmd.play_path(str(p["spec"]), float(p.get("speed", 1.0)), bool(p.get("loop", True)), p.get("keys"))
                if hasattr(hmd, "_path_t0"):  # the path goes on where it was, not from its start
                    hmd._path_t0 = time.monotonic() - (time.time() - float(p["t0_wall"]))
                path = dict(p)
            elif state.get("pose"):
                p = state["pose"]
                hmd.set_pose(p["position"], float(p.get("yaw", 0.0)), float(p.get("pitch", 0.0)))
        rig = r
    except (ValueError, TypeError, KeyError, OSError) as exc:
        if log:
            log.warning("ignored the saved view: %s", exc)
        return np.eye(4), None
    return rig, path


def rig_event_value(rig: np.ndarray, kind: str, value: list) -> list:
    """An HMD input event's value with its controller ray (if any) moved by the rig into the scene.

    A trigger press from the openvr backend carries ``[pressed, ox, oy, oz, dx, dy, dz]`` in the
    tracking space turned z-up (the frame of ``FramePose.head``); the scene frame the interaction
    service picks in is the rig's on top of that: ``origin' = rig @ origin``, ``dir' = R(rig) @ dir``.
    Values without a ray pass through unchanged.
    """
    if kind != "button" or len(value) < 7:
        return list(value)
    return [float(value[0]), *rig_ray(rig, (value[1:4], value[4:7])), *map(float, value[7:])]


def rig_ray(rig: np.ndarray, ray) -> list[float]:
    """A controller ray (origin xyz, direction xyz) from the tracking frame turned z-up (the frame
    of ``FramePose.head``) into the scene: ``origin' = rig @ origin``, ``dir' = R(rig) @ dir``,
    unit length again where it has one. Six floats."""
    o, d = (np.asarray(v, np.float64).reshape(3) for v in ray)
    r = np.asarray(rig, np.float64).reshape(4, 4)
    d = r[:3, :3] @ d
    n = float(np.linalg.norm(d))
    return [*map(float, r[:3, :3] @ o + r[:3, 3]), *map(float, d / n if n > 0 else d)]


class Viewer:
    def __init__(self, hmd, kind: str, run_dir, options: dict, log: logging.Logger):
        self.hmd = hmd
        self.kind = kind  # the HMD backend's name, for the refusal of a pose
        self.run_dir = run_dir
        self.log = log
        self.head = np.eye(4)  # rig @ the HMD's head, in the scene (the turn pivot)
        self.path_note = (
            {
                "spec": str(options["path"]),
                "speed": float(options.get("speed", 1.0)),
                "loop": True,
                "t0_wall": time.time(),
            }
            if options.get("path") and self.posable
            else None
        )
        self.rig, path = restore_view(run_dir, hmd, log)
        self.path_note = path or self.path_note
        self._saved: dict | None = None
        self._saved_t = 0.0

    @property
    def posable(self) -> bool:
        """Whether the head takes poses and paths (simulated, desktop), not a headset's tracking."""
        return hasattr(self.hmd, "set_pose")

    def place_head(self, hmd_head: np.ndarray) -> np.ndarray:
        """This frame's head in the scene: the rig on top of the HMD's pose."""
        self.head = self.rig @ hmd_head
        return self.head

    def navigate(self, move: M.RigMove) -> None:
        old_rig = self.rig
        self.rig = rig_navigate(self.rig, move, pivot=self.head[:3, 3], head=self.head)
        self.head = self.rig @ np.linalg.inv(old_rig) @ self.head  # moves in one frame compose

    def ray(self, ray) -> list[float]:
        return rig_ray(self.rig, ray)

    def event_value(self, kind: str, value: list) -> list:
        return rig_event_value(self.rig, kind, value)

    def _require_posable(self) -> None:
        if not self.posable:
            raise ValueError(f"the {self.kind} HMD takes its poses from the headset")

    def pose_set(self, position, yaw: float, pitch: float) -> dict:
        self._require_posable()
        self.rig = np.eye(4)
        self.path_note = None
        return self.hmd.set_pose(position, yaw, pitch)

    def path_play(self, spec: str, speed: float, loop: bool, keys=None) -> dict:
        self._require_posable()
        self.rig = np.eye(4)
        result = self.hmd.play_path(spec, speed, loop, keys)
        self.path_note = {"spec": str(spec), "speed": float(speed), "loop": bool(loop), "t0_wall": time.time()}
        if keys is not None:
            self.path_note["keys"] = [list(map(float, r)) for r in keys]
        return result

    def save(self, now: float) -> None:
        """Write the viewer's place to the run dir when it changed, at most 4 times a second."""
        if now - self._saved_t < 0.25:
            return
        self._saved_t = now
        state = view_state(self.rig, self.hmd, self.path_note if self.posable else None)
        if state != self._saved:
            try:
                write_view(self.run_dir, state)
                self._saved = state
            except OSError as exc:
                self.log.warning("could not save the view: %s", exc)
