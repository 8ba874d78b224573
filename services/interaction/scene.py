"""The scene the user measures in: the opened clouds, where each is placed, what was picked and measured.

Why one owner: a pick reads the memory-mapped dataset through its cloud's current model matrix,
a measurement differences two picks through the same matrices, a transform changes the matrix that
later picks use, and all of it must survive a restart of the interaction process (``interaction.json``
in the run dir). Held in one object, each of these is a method that returns its record and does no
socket I/O, so it is tested without a process; the service turns what it returns into replies and
published actions.

A one-off transform (a key, the API) is saved at once, so a kill right after it does not bring the
old matrix back; a stream of them (a drag, the trackpad: many a second) at most twice a second and
on :meth:`Scene.close`. A corrupt state file is renamed aside (``<name>.corrupt-<time>``) with a
warning, so the next save does not destroy what may still be recovered by hand.
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import NamedTuple

import numpy as np

from protocol.crs import length_text
from protocol.dataset import open_dataset
from services.interaction import transforms as T
from services.interaction.arguments import clouds_named, fmt_point, vec3
from services.interaction.measure import measurement, measurement_label, point_record
from services.interaction.picking import CloudIndex, first_on_ray, nearest

PICK_RADIUS = 1.0  # world units: a world-coordinate pick snaps at most this far
PICK_RADIUS_PX = 6.0  # pixels: default cone of a ray pick
STREAM_SAVE_S = 0.5  # a stream of transforms is saved at most this often

log = logging.getLogger("interaction")


class OverlayContent(NamedTuple):
    """What render draws over the clouds, as arrays ready for the overlay message."""

    clouds: np.ndarray  # int32[n]: the cloud of each picked point
    world: np.ndarray  # float64[n, 3]: each picked point in its cloud's world coordinates
    segments: np.ndarray  # int32[m, 2]: indices into the points, one line per measurement
    labels: list  # per measurement: its distance and CRS unit


class Scene:
    def __init__(self, datasets: list, arrangement: list, state_path: str | os.PathLike | None = None):
        """``datasets``: one path per cloud; ``arrangement``: the launcher's initial model matrix per
        cloud (16 numbers; missing ones are the identity); ``state_path``: where the points,
        measurements and moved matrices are kept (None: nowhere)."""
        self.datasets = [open_dataset(p) for p in datasets]
        self.index = [CloudIndex(ds) for ds in self.datasets]
        self.initial = [np.asarray(m, np.float64).reshape(4, 4) for m in arrangement]
        self.initial += [np.eye(4)] * (len(self.datasets) - len(self.initial))
        self.path = Path(state_path) if state_path else None
        saved = _read_state(self.path) if self.path and self.path.is_file() else {}
        self.points: dict[str, dict] = saved.get("points", {})
        self.measurements: list[dict] = saved.get("measurements", [])
        self._next_p = saved.get("next_point", 1)
        self._next_m = saved.get("next_measurement", 1)
        moved = saved.get("models", {})
        self.models = [
            np.asarray(moved[str(c)], np.float64).reshape(4, 4) if str(c) in moved else m.copy()
            for c, m in enumerate(self.initial)
        ]
        self.pending: str | None = None  # the trigger's first point, waiting for a second
        self.selected = 0  # the cloud of the last pick: what a key or a drag transforms
        self.resident: dict[int, np.ndarray] = {}  # cloud -> node ids render reports on the GPU
        self.models_saved = 0.0  # monotonic time of the last save of moved matrices
        self._models_dirty = False

    # ---- picking ----------------------------------------------------------------------------------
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
        rec = point_record(f"p{self._next_p}", hit, self.index[hit.cloud].unit, self.models[hit.cloud], how)
        self._next_p += 1
        rec["pick_ms"] = round((time.perf_counter() - t0) * 1e3, 3)
        rec["nodes_read"] = hit.nodes_read
        self.points[rec["id"]] = rec
        self._save()
        return rec

    def pick_point(self, xyz, cloud=None, frame: str = "world", radius=None, scope: str = "all") -> dict:
        """The data point nearest to ``xyz`` over the named cloud (or all), saved as a new point."""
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
            raise ValueError(
                f"no data point within {length_text(r, unit)} of {fmt_point(q)} ({frame} coordinates, "
                f"{'resident nodes' if scope == 'resident' else 'whole dataset'})."
            )
        return self._record(best, f"pick {frame}", t0)

    def pick_ray(
        self,
        origin,
        direction,
        frame: str = "scene",
        radius=None,
        radius_px=None,
        scope: str = "resident",
        cloud=None,
        how: str = "ray",
        focal_px: Callable[[], float] | None = None,
    ) -> dict:
        """The first data point along the ray over the clouds, saved as a new point.

        ``focal_px`` (the viewer's focal length in pixels) is asked for only when a pixel radius
        needs it, so a pick with a world radius works before render has sent a pose."""
        t0 = time.perf_counter()
        best = self._first_on_ray(origin, direction, frame, radius, radius_px, scope, cloud, focal_px)
        return self._record(best, how, t0)

    def ray_hit(self, origin, direction, focal_px: Callable[[], float]) -> np.ndarray | None:
        """The scene position of the first resident data point along a scene ray, or None; saves
        nothing (the desktop view's orbit pivot, what a zoom or a pan moves towards)."""
        try:
            hit = self._first_on_ray(origin, direction, "scene", None, None, "resident", None, focal_px)
        except ValueError:
            return None
        return T.to_scene(self.models[hit.cloud], hit.world)

    def _first_on_ray(self, origin, direction, frame, radius, radius_px, scope, cloud, focal_px):
        o, d = vec3(origin, "origin"), vec3(direction, "direction")
        if not np.linalg.norm(d) > 0:
            raise ValueError("direction must not be zero.")
        if radius is None and radius_px is None:
            radius_px = PICK_RADIUS_PX
        r = 0.0 if radius is None else float(radius)
        tan_px = 0.0 if radius_px is None else float(radius_px) / _focal(focal_px)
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
            if h is not None and h.t / k < best_t:  # in the request's frame: clouds differ in scale
                best, best_t = h, h.t / k
        if best is None:
            what = f"{radius_px:g} px" if radius_px is not None else ""
            what += (" + " if what and r else "") + (f"{r:g} world units" if r else "")
            raise ValueError(
                f"no data point within {what} of the ray from {fmt_point(o)} along {fmt_point(d)} "
                f"({frame} coordinates, {'resident nodes' if scope == 'resident' else 'whole dataset'})."
            )
        return best

    # ---- measuring --------------------------------------------------------------------------------
    def point(self, ref) -> dict:
        """A picked point by id (``p3``) or number (``3``)."""
        key = str(ref)
        if key.isdigit():
            key = f"p{key}"
        if key not in self.points:
            known = ", ".join(self.points) or "none yet"
            raise ValueError(f"no picked point {ref!r} (picked: {known}).")
        return self.points[key]

    def measure(self, a, b) -> dict:
        """The measurement from picked point ``a`` to ``b``, saved."""
        pa = self.point(a)
        unit = self.index[pa["cloud"]].unit
        pb = self.point(b)
        m = measurement(f"m{self._next_m}", pa, pb, [ix.scale for ix in self.index], self.models, unit)
        self._next_m += 1
        self.measurements.append(m)
        self._save()
        return m

    def measure_from_pending(self, pid: str) -> dict | None:
        """The trigger's pairing: the measurement from the point waiting for a second one to ``pid``,
        or None when ``pid`` becomes the one waiting."""
        pending = self.pending
        if pending and pending in self.points and pending != pid:
            m = self.measure(pending, pid)
            self.pending = None
            return m
        self.pending = pid
        return None

    def clear(self) -> int:
        """Forget every picked point and measurement; how many measurements there were."""
        n = len(self.measurements)
        self.points.clear()
        self.measurements.clear()
        self.pending = None
        self._save()
        return n

    def teleport_target(self) -> np.ndarray:
        """Where a teleport goes (scene coordinates): the waiting point, else the last picked one."""
        target = self.points.get(self.pending or "") or (self.points[list(self.points)[-1]] if self.points else None)
        if target is None:
            raise ValueError("pick a point first (trigger or m), then teleport to it.")
        return T.to_scene(self.models[target["cloud"]], target["world"])

    # ---- placing the clouds -----------------------------------------------------------------------
    def transform(
        self, cloud, scale=None, rotate_z=None, pivot=None, reset: bool = False, matrix=None, stream: bool = False
    ) -> dict:
        """Scale/rotate (about ``pivot``, default the cloud's centre), set or reset a cloud's model
        matrix; the new placement."""
        (c,) = clouds_named(cloud, len(self.datasets))
        if matrix is not None:
            new = T.as_matrix(matrix)
        else:
            new = self.initial[c].copy() if reset else self.models[c]
            if scale is not None or rotate_z:
                ds = self.datasets[c].meta
                new = T.compose(
                    new,
                    scale=None if scale is None else float(scale),
                    rotate={"z": float(rotate_z)} if rotate_z else None,
                    pivot=None if pivot is None else vec3(pivot, "pivot"),
                    bbox=(ds.bbox_min, ds.bbox_max),
                )
        self.models[c] = new
        self._models_dirty = True
        self.save_models(force=not stream)
        ds = self.datasets[c].meta
        return {
            "cloud": c,
            "matrix": new.ravel().tolist(),
            "scale": T.uniform_scale(new),
            "rotate_z_deg": math.degrees(math.atan2(new[1, 0], new[0, 0])),
            "centre": T.centre(new, ds.bbox_min, ds.bbox_max).tolist(),
        }

    def moved(self) -> list[tuple[int, list]]:
        """``(cloud, 16 floats)`` of every cloud placed away from its initial arrangement."""
        return [(c, m.ravel().tolist()) for c, m in enumerate(self.models) if not np.array_equal(m, self.initial[c])]

    def save_models(self, force: bool = False) -> None:
        """Save moved matrices not saved yet: with ``force``, or when the last save is old enough."""
        now = time.monotonic()
        if self._models_dirty and (force or now - self.models_saved >= STREAM_SAVE_S):
            self._save()
            self._models_dirty, self.models_saved = False, now

    # ---- what render draws ------------------------------------------------------------------------
    def overlay_key(self) -> tuple:
        """Changes whenever :meth:`overlay` does (point ids and measurement count), and is cheap:
        the service's loop asks every turn and packs arrays only on a change."""
        return tuple(self.points), len(self.measurements)

    def overlay(self) -> OverlayContent:
        """Every picked point and a labelled line per measurement between two of them."""
        ids = list(self.points)
        at = {pid: i for i, pid in enumerate(ids)}
        pts = self.points
        clouds = np.array([int(pts[i]["cloud"]) for i in ids], np.int32)
        world = np.array([[float(v) for v in pts[i]["world"]] for i in ids], np.float64).reshape(-1, 3)
        shown = [m for m in self.measurements if m.get("a") in at and m.get("b") in at]
        seg = np.array([(at[m["a"]], at[m["b"]]) for m in shown], np.int32).reshape(-1, 2)
        return OverlayContent(clouds, world, seg, [measurement_label(m) for m in shown])

    # ---- persistence ------------------------------------------------------------------------------
    def _save(self) -> None:
        if self.path is None:
            return
        tmp = self.path.with_suffix(".tmp")
        tmp.write_text(
            json.dumps(
                {
                    "points": self.points,
                    "measurements": self.measurements,
                    "models": {str(c): m for c, m in self.moved()},
                    "next_point": self._next_p,
                    "next_measurement": self._next_m,
                }
            )
        )
        os.replace(tmp, self.path)

    def close(self) -> None:
        self.save_models(force=True)
        for ds in self.datasets:
            ds.close()


def _focal(focal_px: Callable[[], float] | None) -> float:
    if focal_px is None:
        raise ValueError("no view to count pixels in: give the pick radius in world units (radius).")
    return focal_px()


def _read_state(path: Path) -> dict:
    """The saved fields of ``path``, or none when it cannot be read or is corrupt (then moved aside)."""
    try:
        text = path.read_text()
    except OSError as exc:
        log.warning("cannot read %s (%s): starting without saved points, measurements and transforms", path, exc)
        return {}
    try:
        raw = json.loads(text)
        if not isinstance(raw, dict):
            raise ValueError(f"a JSON {type(raw).__name__}, not an object")
        points = dict(raw.get("points", {}))
        meas = list(raw.get("measurements", []))
        return {
            "points": points,
            "measurements": meas,
            "models": dict(raw.get("models", {})),
            "next_point": int(raw.get("next_point", len(points) + 1)),
            "next_measurement": int(raw.get("next_measurement", len(meas) + 1)),
        }
    except (ValueError, TypeError) as exc:
        aside = path.with_name(f"{path.name}.corrupt-{time.strftime('%Y%m%d-%H%M%S')}")
        try:
            os.replace(path, aside)
            where = f"moved to {aside.name}"
        except OSError as err:
            where = f"could not be moved aside ({err})"
        log.warning(
            "%s is corrupt (%s): %s; starting without saved points, measurements and transforms", path, exc, where
        )
        return {}
