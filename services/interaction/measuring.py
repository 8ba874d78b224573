"""Picking a data point (near a position, or along a ray) across the clouds, and measuring
between two picks: the interaction service's part that turns a request into a saved record.

Why apart from :mod:`services.interaction.picking`: that module only searches one cloud's
memory-mapped nodes; this one checks the request's arguments, chooses the clouds and the nodes
(all of them, or those render reports resident), maps scene coordinates to each cloud's world
through its model matrix, keeps the best hit over all clouds, and records it in the state
(:class:`services.interaction.measure.Measurements`) with its unit and timing. A mix-in of
:class:`services.interaction.service.Interaction`, which holds what it reads: ``datasets``,
``index``, ``models``, ``resident``, ``pose``, ``state``, ``counts``, ``log`` and ``selected``.
"""
from __future__ import annotations

import math
import time

import numpy as np

from services.interaction import transforms as T
from services.interaction.arguments import clouds_named, fmt_point, vec3
from services.interaction.measure import point_record
from services.interaction.picking import first_on_ray, nearest

PICK_RADIUS = 1.0           # world units: a world-coordinate pick snaps at most this far
PICK_RADIUS_PX = 6.0        # pixels: default cone of a ray pick


class Measuring:
    def _nodes(self, c: int, scope: str) -> np.ndarray:
        if scope == "all":
            return self.index[c].candidates(None)
        if scope != "resident":
            raise ValueError(f"scope must be resident or all, not {scope!r}.")
        r = self.resident.get(c)
        if r is None or len(r) == 0:
            raise ValueError(f"render has reported no resident nodes of cloud {c} yet (try scope all).")
        return self.index[c].candidates(r)

    def _record(self, hit, how: str, t0: float) -> dict:
        self.selected = hit.cloud
        rec = point_record(self.state.new_point_id(), hit, self.index[hit.cloud].unit, self.models[hit.cloud], how)
        rec["pick_ms"] = round((time.perf_counter() - t0) * 1e3, 3)
        rec["nodes_read"] = hit.nodes_read
        self.state.add_point(rec)
        self.counts["picks"] += 1
        self.counts["pick_ms"] = rec["pick_ms"]
        self.log.info("picked %s: cloud %d node %d %s %s (%s, %.2f ms)", rec["id"], hit.cloud, hit.node,
                      fmt_point(hit.world), rec["unit"], how, rec["pick_ms"])
        return rec

    def pick_point(self, xyz, cloud=None, frame: str = "world", radius=None, scope: str = "all") -> dict:
        t0 = time.perf_counter()
        q = vec3(xyz, "xyz")
        r = PICK_RADIUS if radius is None else float(radius)
        if not r > 0:
            raise ValueError("radius must be a positive number of world units.")
        if frame not in ("world", "scene"):
            raise ValueError(f"frame must be world or scene, not {frame!r}.")
        best = None
        for c in clouds_named(cloud, len(self.datasets)):
            qw = q if frame == "world" else T.to_world(self.models[c], q)
            h = nearest(self.index[c], c, qw, r, self._nodes(c, scope))
            if h is not None and (best is None or h.offset < best.offset):
                best = h
        if best is None:
            unit = self.index[clouds_named(cloud, len(self.datasets))[0]].unit["name"]
            raise ValueError(f"no data point within {r:g} {unit} of {fmt_point(q)} ({frame} coordinates, "
                             f"{'resident nodes' if scope == 'resident' else 'whole dataset'}).")
        return self._record(best, f"pick {frame}", t0)

    def focal_px(self) -> float:
        if self.pose is None:
            raise ValueError("no pose from render yet: give the pick radius in world units (radius).")
        p = np.asarray(self.pose.projs[0], np.float64).reshape(4, 4)
        return float(abs(p[1, 1]) * self.pose.height / 2.0)

    def eye_ray(self) -> tuple[list, list]:
        """The eye centre's line of sight (scene frame): the desktop's and a controller-less pick."""
        if self.pose is None:
            raise ValueError("no pose from render yet: cannot aim a pick.")
        head = np.asarray(self.pose.head, np.float64).reshape(4, 4)
        return head[:3, 3].tolist(), (-head[:3, 2]).tolist()

    def pick_ray(self, origin, direction, frame: str = "scene", radius=None, radius_px=None,
                 scope: str = "resident", cloud=None, how: str = "ray") -> dict:
        t0 = time.perf_counter()
        o, d = vec3(origin, "origin"), vec3(direction, "direction")
        if not np.linalg.norm(d) > 0:
            raise ValueError("direction must not be zero.")
        if radius is None and radius_px is None:
            radius_px = PICK_RADIUS_PX
        r = 0.0 if radius is None else float(radius)
        tan_px = 0.0 if radius_px is None else float(radius_px) / self.focal_px()
        if r < 0 or tan_px < 0:
            raise ValueError("pick radii must not be negative.")
        if frame not in ("world", "scene"):
            raise ValueError(f"frame must be world or scene, not {frame!r}.")
        best, best_t = None, math.inf
        for c in clouds_named(cloud, len(self.datasets)):
            if frame == "scene":
                ow, dw, k = T.ray_to_world(self.models[c], o, d)
            else:
                ow, dw, k = o, d / np.linalg.norm(d), 1.0
            h = first_on_ray(self.index[c], c, ow, dw, r, tan_px, self._nodes(c, scope))
            if h is not None and h.t / k < best_t:
                best, best_t = h, h.t / k
        if best is None:
            what = f"{radius_px:g} px" if radius_px is not None else ""
            what += (" + " if what and r else "") + (f"{r:g} world units" if r else "")
            raise ValueError(f"no data point within {what} of the ray from {fmt_point(o)} along {fmt_point(d)} "
                             f"({frame} coordinates, {'resident nodes' if scope == 'resident' else 'whole dataset'}).")
        return self._record(best, how, t0)

    def measure(self, a, b) -> dict:
        pa = self.state.point(a)
        unit = self.index[pa["cloud"]].unit
        m = self.state.measure(a, b, [ix.scale for ix in self.index], self.models)
        if unit["metres"]:
            m["metres_per_unit"] = unit["metres"]
            for k in ("horizontal", "vertical", "slope"):
                m[f"{k}_m"] = m[k] * unit["metres"]
        self.state.list[-1] = m
        self.state.save()
        self.counts["measurements"] = len(self.state.list)
        return m
