"""The simulated HMD: a real headset's optics and clock without the headset.

It behaves like the compositor: ``wait_poses`` sleeps to the next 90 Hz vsync (a frame that ran
long skips vsyncs and reports how many it missed), then returns the head pose predicted for that
frame's photon time (vsync + one period), taken from the current head path. ``submit`` waits for
the GPU to finish the eye images, which is what handing textures to a compositor costs.

The head is either held still (``set_pose``) or follows a path (``play_path``: built-in names or a
recorded file, see :mod:`paths`). The rendered size is ``scale`` times the Vive's 1080x1200 per
eye (tests and the demo on llvmpipe use 0.15, i.e. 162x180; a GPU runs 1.0 or more).
"""

from __future__ import annotations

import time

import numpy as np

from services.render.hmd import FramePose
from services.render.hmd import paths as P
from services.render.hmd.optics import VIVE, eye_offset, head_matrix, hidden_area_mesh, projection


class SimulatedHMD:
    kind = "simulated"
    eye_count = 2
    has_window = False  # the desktop backends show a window (and the heads-up display in it)

    def __init__(self, *, scale: float, scene: dict, path: str | None = None, speed: float = 1.0, optics=VIVE):
        self.optics = optics
        self.scene = scene
        self.size = optics.eye_size(scale)
        self.period = 1.0 / optics.hz
        self._meshes = [hidden_area_mesh(optics.tangents[e], optics.visible_tan) for e in (0, 1)]
        self._projs = [projection(optics.tangents[e]) for e in (0, 1)]
        self._t0 = time.monotonic()
        self._k = 0
        self._pose = P.overview_pose(scene)
        self._path = None
        self._path_t0 = 0.0
        self._speed = speed
        self._loop = True
        if path:
            self.play_path(path, speed)

    # ---- pose source --------------------------------------------------------------------------
    def set_pose(self, position, yaw: float = 0.0, pitch: float = 0.0) -> dict:
        self._path = None
        self._pose = (np.asarray(position, np.float64), float(yaw), float(pitch))
        return {"position": list(map(float, position)), "yaw": yaw, "pitch": pitch}

    def play_path(self, spec: str, speed: float = 1.0, loop: bool = True, keys=None) -> dict:
        """Follow the path ``spec`` names, or (``keys``: rows t, x, y, z, yaw, pitch) those poses."""
        self._path = P.resolve(spec, self.scene, keys)
        self._path_t0, self._speed, self._loop = time.monotonic(), float(speed), bool(loop)
        return {"path": self._path.name, "duration_s": self._path.duration / max(self._speed, 1e-9), "loop": self._loop}

    def head_at(self, t: float):
        if self._path is None:
            return self._pose
        s = (t - self._path_t0) * self._speed
        d = self._path.duration
        if d != float("inf") and d > 0:
            s = s % d if self._loop else min(s, d)
        return self._path.at(s)

    def path_state(self) -> dict:
        if self._path is None:
            return {"path": None}
        s = (time.monotonic() - self._path_t0) * self._speed
        return {
            "path": self._path.name,
            "elapsed_s": s,
            "duration_s": self._path.duration,
            "done": (not self._loop) and s >= self._path.duration,
        }

    # ---- the compositor's side ---------------------------------------------------------------
    def wait_poses(self) -> FramePose:
        now = time.monotonic()
        self._k += 1
        target = self._t0 + self._k * self.period
        missed = 0
        if now > target:
            missed = int((now - target) / self.period) + 1
            self._k += missed
            target = self._t0 + self._k * self.period
        time.sleep(max(0.0, target - time.monotonic()))
        t_display = target + self.period
        pos, yaw, pitch = self.head_at(t_display)
        return FramePose(head_matrix(pos, yaw, pitch), t_display, missed)

    def eye_to_head(self, eye: int) -> np.ndarray:
        return eye_offset(eye, self.optics.ipd)

    def projection(self, eye: int) -> np.ndarray:
        return self._projs[eye]

    def tangents(self, eye: int) -> tuple:
        return self.optics.tangents[eye]

    def hidden_mesh(self, eye: int) -> np.ndarray:
        return self._meshes[eye]

    def submit(self, pipeline, ctx) -> None:
        ctx.finish()

    def poll_input(self) -> list:
        return []

    def close(self) -> None:
        pass
