"""Moving clouds (scale, rotate, set or reset a cloud's model matrix) and the viewer (navigate,
teleport): the interaction service's part that changes where things are in the scene.

Why here and not in render: the matrix must outlive a render or lod restart, so interaction owns
it, saves it in the run dir (a one-off change at once, a drag stream at most twice a second) and
publishes it as ``cloud_transform`` on every change and again every second (:meth:`republish`).
The rig itself is render's: ``navigate`` only sends the move. The matrix arithmetic is in
:mod:`services.interaction.transforms`. A mix-in of :class:`services.interaction.service.Interaction`,
which holds what it reads and writes: ``datasets``, ``initial``, ``models``, ``pose``, ``state``,
``counts``, ``log``, ``pub``, ``_models_dirty``, ``_models_saved``, and its ``publish``.
"""
from __future__ import annotations

import math
import time

import numpy as np

from protocol import messages as M
from services.interaction import transforms as T
from services.interaction.arguments import clouds_named, fmt_point, vec3


class CloudMoves:
    def transform(self, cloud, scale=None, rotate_z=None, pivot=None, reset: bool = False, matrix=None,
                  stream: bool = False) -> dict:
        """Scale/rotate (or set, or reset) a cloud's model matrix, publish it and save it.

        A one-off transform (a key, the API) is saved at once: a kill right after it must not
        bring the old matrix back. ``stream`` (a drag, the trackpad: many a second) is saved at
        most twice a second, and on close."""
        (c,) = clouds_named(cloud, len(self.datasets))
        if matrix is not None:
            new = T.as_matrix(matrix)
        else:
            new = self.initial[c].copy() if reset else self.models[c]
            if scale is not None or rotate_z:
                ds = self.datasets[c].meta
                new = T.compose(new, scale=None if scale is None else float(scale),
                                rotate={"z": float(rotate_z)} if rotate_z else None,
                                pivot=None if pivot is None else vec3(pivot, "pivot"),
                                bbox=(ds.bbox_min, ds.bbox_max))
        self.models[c] = new
        if np.array_equal(new, self.initial[c]):
            self.state.models.pop(str(c), None)
        else:
            self.state.models[str(c)] = new.ravel().tolist()
        self._models_dirty = True
        self.save_models(force=not stream)
        self.publish(M.Action("cloud_transform", {"cloud": c, "matrix": new.ravel().tolist()}))
        self.counts["transforms"] += 1
        ds = self.datasets[c].meta
        centre = T.centre(new, ds.bbox_min, ds.bbox_max)
        self.log.info("cloud %d: scale %.4g, centre %s", c, T.uniform_scale(new), fmt_point(centre))
        return {"cloud": c, "matrix": new.ravel().tolist(), "scale": T.uniform_scale(new),
                "rotate_z_deg": math.degrees(math.atan2(new[1, 0], new[0, 0])), "centre": centre.tolist()}

    def navigate(self, translate=None, yaw=None, teleport=None, reset: bool = False) -> dict:
        args: dict = {}
        t = np.zeros(3) if translate is None else vec3(translate, "translate")
        if teleport is not None:
            if self.pose is None:
                raise ValueError("no pose from render yet: cannot teleport.")
            head = np.asarray(self.pose.head, np.float64).reshape(4, 4)
            t = t + vec3(teleport, "teleport") - head[:3, 3]
        if np.any(t):
            args["translate"] = t.tolist()
        if yaw:
            args["yaw"] = float(yaw)
        if reset:
            args["reset"] = True
        if not args:
            raise ValueError("navigate needs translate, yaw, teleport or reset.")
        self.publish(M.Action("navigate", args))
        return args

    def save_models(self, force: bool = False) -> None:
        now = time.monotonic()
        if self._models_dirty and (force or now - self._models_saved >= 0.5):
            self.state.save()
            self._models_dirty, self._models_saved = False, now

    def republish(self) -> None:
        """Transformed clouds' matrices, every second: a restarted render or lod catches up."""
        for c, m in enumerate(self.models):
            if not np.array_equal(m, self.initial[c]):
                self.send(self.pub, M.Action("cloud_transform", {"cloud": c, "matrix": m.ravel().tolist()}))
