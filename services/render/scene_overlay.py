"""What the renderer draws over the clouds: interaction's measuring overlay (a marker per picked
point, a line and a distance label per measurement) and the controllers' pointer rays.

Why render turns the overlay into the scene and not interaction: a picked point is a float64
world coordinate of its cloud, and only render holds the clouds' current model matrices, so a
marker moves with its cloud in the same frame. Interaction repeats its overlay every second (a
restarted render catches up), so the same overlay through the same matrices again costs a
comparison, not a re-upload. A renderer without an overlay pass (:class:`OverlayRenderer`) is
handed nothing and the counters stay 0.
"""

from __future__ import annotations

import logging

import numpy as np

from protocol import messages as M
from services.render.cloud_models import CloudModels
from services.render.point_renderer import OverlayRenderer, PointRenderer


def overlay_scene(clouds, world, models) -> np.ndarray:
    """Picked points (``overlay`` message: float64 world coordinates of their clouds) in the scene,
    through each cloud's float64 model matrix; a point of an unknown cloud stays where it is."""
    clouds = np.asarray(clouds, np.int64).reshape(-1)
    w = np.asarray(world, np.float64).reshape(-1, 3)
    if len(clouds) != len(w):
        raise ValueError(f"overlay: {len(clouds)} clouds for {len(w)} points.")
    out = w.copy()
    for c in np.unique(clouds):  # a handful of clouds, not a loop over points
        if 0 <= c < len(models):
            m = np.asarray(models[c], np.float64).reshape(4, 4)
            sel = clouds == c
            out[sel] = w[sel] @ m[:3, :3].T + m[:3, 3]
    return out


class SceneOverlay:
    def __init__(self, renderer: PointRenderer, log: logging.Logger):
        self.out = renderer if isinstance(renderer, OverlayRenderer) else None
        self.log = log
        self.msg = None  # newest overlay from interaction
        self.pending = False  # a new overlay or moved clouds since the last update()
        self.shown = None  # what the renderer holds: the overlay's arrays and labels, matrices' version
        self.points = 0  # heartbeat: markers and labels drawn now
        self.labels = 0
        self._pointers_shown = False  # controller rays handed to the renderer last frame

    def received(self, msg: M.Overlay) -> None:
        self.msg = msg
        self.pending = True

    def clouds_moved(self) -> None:
        self.pending = True

    def update(self, clouds: CloudModels) -> None:
        """Hand the newest overlay to the renderer in scene coordinates, when it or the clouds'
        matrices changed since it was last handed over."""
        if not self.pending:
            return
        self.pending = False
        msg = self.msg
        if msg is None or self.out is None:
            return
        labels = msg.labels if isinstance(msg.labels, list) and msg.labels else None
        key = (
            msg.clouds.tobytes(),
            msg.points.tobytes(),
            msg.segments.tobytes(),
            tuple(map(str, labels or ())),
            clouds.version,
        )
        if key == self.shown:
            return
        try:
            pts = overlay_scene(msg.clouds, msg.points, clouds.matrices)
            segs = msg.segments
            if labels is not None and len(labels) != len(segs):  # the lines still show
                self.log.warning("overlay: %d labels for %d measurements; drawn without labels", len(labels), len(segs))
                labels = None
            self.out.set_overlay(pts, segs, labels=labels)
        except (ValueError, TypeError) as exc:
            self.log.warning("skipped an overlay from interaction: %s", exc)
            return
        self.shown = key
        self.points = len(pts)
        self.labels = len(labels or ())

    def show_pointers(self, rays, to_scene) -> None:
        """The controllers' rays (tracking frame) for the next frame, through ``to_scene``; once
        more when they went away, so the renderer stops drawing them."""
        if self.out is None or not (rays or self._pointers_shown):
            return
        self.out.set_pointers([to_scene(r) for r in rays])
        self._pointers_shown = bool(rays)
