"""The overlay message render draws over the clouds: every picked point (in its cloud's world
coordinates) and one labelled line per measurement.

Why sent on change and again every second: render keeps the last overlay it received and hands
it to its pipeline only when the content differs, so a repeat costs it little, and a restarted
render gets the current picture within a second. The seq grows with every change (the same seq
again: nothing new). The cheap change check (point ids and measurement count) keeps the loop
from packing arrays that did not change. A mix-in of
:class:`services.interaction.service.Interaction`, which holds ``state``, ``pub``, ``_overlay_key``
and ``_overlay_seq``.
"""
from __future__ import annotations

import numpy as np

from protocol import messages as M
from services.interaction.measure import measurement_label


class OverlayPublisher:
    def overlay(self) -> M.Overlay:
        """What render draws: every picked point (world, its cloud) and a line per measurement."""
        ids = list(self.state.points)
        at = {pid: i for i, pid in enumerate(ids)}
        pts = self.state.points
        clouds = np.array([int(pts[i]["cloud"]) for i in ids], np.int32)
        world = np.array([[float(v) for v in pts[i]["world"]] for i in ids], np.float64).reshape(-1, 3)
        shown = [m for m in self.state.list if m.get("a") in at and m.get("b") in at]
        seg = np.array([(at[m["a"]], at[m["b"]]) for m in shown], np.int32).reshape(-1, 2)
        return M.Overlay(self._overlay_seq, clouds, world, seg,
                         [measurement_label(m) for m in shown])

    def publish_overlay(self, force: bool = False) -> None:
        """The overlay when the points or measurements changed (cheap check: ids and count), or
        with ``force`` (every second: a restarted render catches up)."""
        key = (tuple(self.state.points), len(self.state.list))
        if key != self._overlay_key:
            self._overlay_key = key
            self._overlay_seq += 1
        elif not force:
            return
        self.send(self.pub, self.overlay())
