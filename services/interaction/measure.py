"""Distances between picked points (paper section 3.4 (3)), the way a surveyor reads them.

A picked point is stored in its cloud's *own* world coordinates (the dataset's CRS, float64) with
the stored quantized integers; a cloud's model transform (scale, rotate) never changes a
measurement. Two points of one cloud are differenced in integers first, ``(qb - qa) * scale``,
so a 1 mm grid at 1e6..1e7 m measures exactly (no cancellation of two large float64 numbers).
Points of two different clouds are compared through the current scene placement, in the first
point's world frame.

Reported: ``dx, dy, dz`` (b - a, world units), ``horizontal`` (hypot of dx, dy), ``vertical``
(|dz|), ``slope`` (3D distance), ``slope_angle_deg`` (elevation angle of a->b), ``azimuth_deg``
(grid bearing of a->b, clockwise from +y / grid north), the CRS ``unit`` and ``slope_m`` in metres
when the unit is known.
"""
from __future__ import annotations

import json
import logging
import math
import os
import time
from pathlib import Path

import numpy as np

from protocol.crs import unit_symbol
from services.interaction import transforms as T


def point_record(pid: str, hit, unit: dict, model: np.ndarray, how: str) -> dict:
    return {"id": pid, "cloud": hit.cloud, "node": hit.node, "index": hit.index,
            "world": list(hit.world), "quantized": list(hit.quantized),
            "scene": T.to_scene(model, hit.world).tolist(), "unit": unit["name"],
            "offset": hit.offset, "ray_t": hit.t, "how": how}


def quantized_length(q, scale) -> np.ndarray:
    """Integer steps times the scale, correctly rounded for decimal scales: 64198 steps of 0.001
    are 64.198 (``64198 / 1000``), not 64.19800000000001 (``64198 * 0.001``)."""
    q = np.asarray(q, np.int64)
    s = np.asarray(scale, np.float64).reshape(3)
    out = q * s
    inv = np.round(1.0 / s)
    decimal = (inv >= 1) & (np.abs(inv * s - 1.0) < 1e-12) & (np.abs(q) < 2**53)
    out[decimal] = q[decimal] / inv[decimal]
    return out


def distance(a: dict, b: dict, scales: list, models: list) -> dict:
    """The measurement from point ``a`` to point ``b`` (records of :func:`point_record`)."""
    ca, cb = int(a["cloud"]), int(b["cloud"])
    if ca == cb:
        q = np.asarray(b["quantized"], np.int64) - np.asarray(a["quantized"], np.int64)
        d = quantized_length(q, scales[ca])
        how = "quantized"
    else:      # across clouds: b through both placements into a's world frame
        bw = T.to_world(models[ca], T.to_scene(models[cb], b["world"]))
        d = bw - np.asarray(a["world"], np.float64)
        how = "scene placement"
    dx, dy, dz = (float(v) for v in d)
    horizontal = math.hypot(dx, dy)
    slope = math.hypot(dx, dy, dz)
    return {"a": a["id"], "b": b["id"], "dx": dx, "dy": dy, "dz": dz, "horizontal": horizontal,
            "vertical": abs(dz), "slope": slope,
            "slope_angle_deg": math.degrees(math.atan2(dz, horizontal)) if slope else 0.0,
            "azimuth_deg": math.degrees(math.atan2(dx, dy)) % 360.0 if horizontal else 0.0,
            "how": how}


def measurement_label(m: dict) -> str:
    """What render writes beside a measurement's line: the 3D distance with three decimals in the
    CRS unit (``12.345 m``, ``40.502 ftUS``; no unit when the CRS has none). A damaged record (a
    hand-edited interaction.json) gets ``?``: the overlay is built in the service's loop."""
    try:
        return f"{float(m['slope']):.3f} {unit_symbol(m.get('unit'))}".rstrip()
    except (KeyError, TypeError, ValueError, AttributeError):
        return "?"


class Measurements:
    """Picked points and measurements of a run; saved to ``interaction.json`` in the run dir so a
    restarted interaction service keeps them (and the cloud transforms)."""

    def __init__(self, path: str | os.PathLike | None = None):
        self.path = Path(path) if path else None
        self.points: dict[str, dict] = {}
        self.list: list[dict] = []
        self.pending: str | None = None          # the trigger's first point, waiting for a second
        self.models: dict[str, list] = {}        # cloud -> 16 floats, only transformed clouds
        self._next_p = self._next_m = 1
        if self.path and self.path.is_file():
            self._load()

    def _load(self) -> None:
        """Read the saved state; a corrupt file is renamed aside (``<name>.corrupt-<time>``) with a
        warning, so the next save does not destroy what may still be recovered by hand."""
        log = logging.getLogger("interaction")
        try:
            text = self.path.read_text()
        except OSError as exc:
            log.warning("cannot read %s (%s): starting without saved points, measurements and transforms",
                        self.path, exc)
            return
        try:
            raw = json.loads(text)
            if not isinstance(raw, dict):
                raise ValueError(f"a JSON {type(raw).__name__}, not an object")
            points = dict(raw.get("points", {}))
            meas = list(raw.get("measurements", []))
            models = dict(raw.get("models", {}))
            next_p = int(raw.get("next_point", len(points) + 1))
            next_m = int(raw.get("next_measurement", len(meas) + 1))
        except (ValueError, TypeError) as exc:
            aside = self.path.with_name(f"{self.path.name}.corrupt-{time.strftime('%Y%m%d-%H%M%S')}")
            try:
                os.replace(self.path, aside)
                where = f"moved to {aside.name}"
            except OSError as err:
                where = f"could not be moved aside ({err})"
            log.warning("%s is corrupt (%s): %s; starting without saved points, measurements and transforms",
                        self.path, exc, where)
            return
        self.points, self.list, self.models = points, meas, models
        self._next_p, self._next_m = next_p, next_m

    def new_point_id(self) -> str:
        pid = f"p{self._next_p}"
        self._next_p += 1
        return pid

    def add_point(self, rec: dict) -> dict:
        self.points[rec["id"]] = rec
        self.save()
        return rec

    def point(self, ref) -> dict:
        key = str(ref)
        if key.isdigit():
            key = f"p{key}"
        if key not in self.points:
            known = ", ".join(self.points) or "none yet"
            raise ValueError(f"no picked point {ref!r} (picked: {known}).")
        return self.points[key]

    def measure(self, a, b, scales, models) -> dict:
        pa, pb = self.point(a), self.point(b)
        m = {"id": f"m{self._next_m}", **distance(pa, pb, scales, models), "unit": pa["unit"],
             "world_a": pa["world"], "world_b": pb["world"], "cloud_a": pa["cloud"], "cloud_b": pb["cloud"]}
        self._next_m += 1
        self.list.append(m)
        self.save()
        return m

    def clear(self) -> int:
        n = len(self.list)
        self.points.clear()
        self.list.clear()
        self.pending = None
        self.save()
        return n

    def save(self) -> None:
        if self.path is None:
            return
        tmp = self.path.with_suffix(".tmp")
        tmp.write_text(json.dumps({"points": self.points, "measurements": self.list, "models": self.models,
                                   "next_point": self._next_p, "next_measurement": self._next_m}))
        os.replace(tmp, self.path)
