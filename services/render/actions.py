"""What render takes from interaction's ``interaction_pub``: the ``navigate`` and
``cloud_transform`` actions and the measuring overlay.

Why here and not in interaction: render owns the rig and the model matrices of the nodes on the
GPU, so a move must land in this process between two frames; interaction repeats its transforms
and overlay every second (a restarted render catches up), so the same matrix or the same overlay
again must cost a comparison, not a re-upload. A malformed action raises before anything changes.
A mix-in of :class:`services.render.service.Render`, which holds ``rig``, ``head``, ``models``,
``res``, ``pipe``, ``overlay_msg``, ``overlay_shown``, the heartbeat counters and ``log``.
"""
from __future__ import annotations

import numpy as np

from protocol import messages as M
from services.render.service_state import apply_cloud_model, overlay_scene, rig_navigate


class InteractionActions:
    def action(self, msg: M.Action) -> bool:
        """Apply one action from interaction; True when the overlay must follow (a cloud moved).
        A malformed one raises before anything changes (the caller skips it with a warning)."""
        if msg.name == "navigate":
            self.rig = rig_navigate(self.rig, msg.args, pivot=self.head[:3, 3])
        elif msg.name == "cloud_transform":
            c = int(msg.args.get("cloud", 0))
            m = np.asarray(msg.args["matrix"], np.float64).reshape(4, 4)
            if not np.isfinite(m).all():
                raise ValueError("the matrix is not finite")
            # the same matrix again (interaction repeats them every second): nothing to do
            if 0 <= c < len(self.models) and not np.array_equal(self.models[c], m):
                self.models[c] = m          # nodes uploaded from now on
                self.overlay_shown = None     # picked points move with their cloud
                if apply_cloud_model(self.pipe, self.res.keys_of_cloud(c), m):
                    self.transforms += 1
                    self.model_note[f"model_{c}"] = m.ravel().tolist()
                else:
                    self.log.warning("this pipeline cannot move resident nodes: cloud %d moves as it reloads", c)
                return True
        return False

    def update_overlay(self) -> None:
        """Hand the newest overlay to the pipeline in scene coordinates (only when it changed:
        interaction repeats it every second)."""
        msg = self.overlay_msg
        setter = getattr(self.pipe, "set_overlay", None)
        if msg is None or not callable(setter):
            return
        labels = msg.labels if isinstance(msg.labels, list) and msg.labels else None
        key = (msg.clouds.tobytes(), msg.points.tobytes(), msg.segments.tobytes(), tuple(map(str, labels or ())))
        if key == self.overlay_shown:
            return
        try:
            pts = overlay_scene(msg.clouds, msg.points, self.models)
            segs = msg.segments
            if labels is not None and len(labels) != len(segs):      # the lines still show
                self.log.warning("overlay: %d labels for %d measurements; drawn without labels", len(labels), len(segs))
                labels = None
            setter(pts, segs, labels=labels)
        except (ValueError, TypeError) as exc:
            self.log.warning("skipped an overlay from interaction: %s", exc)
            return
        self.overlay_shown = key
        self.overlay_points = len(pts)
        self.overlay_labels = len(labels or ())
