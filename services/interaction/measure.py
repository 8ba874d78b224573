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

import math

import numpy as np

from protocol.crs import unit_symbol
from services.interaction import transforms as T


def point_record(pid: str, hit, unit: dict, model: np.ndarray, how: str) -> dict:
    return {
        "id": pid,
        "cloud": hit.cloud,
        "node": hit.node,
        "index": hit.index,
        "world": list(hit.world),
        "quantized": list(hit.quantized),
        "scene": T.to_scene(model, hit.world).tolist(),
        "unit": unit["name"],
        "offset": hit.offset,
        "ray_t": hit.t,
        "how": how,
    }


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
    else:  # across clouds: b through both placements into a's world frame
        bw = T.to_world(models[ca], T.to_scene(models[cb], b["world"]))
        d = bw - np.asarray(a["world"], np.float64)
        how = "scene placement"
    dx, dy, dz = (float(v) for v in d)
    horizontal = math.hypot(dx, dy)
    slope = math.hypot(dx, dy, dz)
    return {
        "a": a["id"],
        "b": b["id"],
        "dx": dx,
        "dy": dy,
        "dz": dz,
        "horizontal": horizontal,
        "vertical": abs(dz),
        "slope": slope,
        "slope_angle_deg": math.degrees(math.atan2(dz, horizontal)) if slope else 0.0,
        "azimuth_deg": math.degrees(math.atan2(dx, dy)) % 360.0 if horizontal else 0.0,
        "how": how,
    }


def measurement(mid: str, a: dict, b: dict, scales: list, models: list, unit: dict) -> dict:
    """The record of measurement ``mid`` from ``a`` to ``b``, built whole (the lengths in metres too,
    when ``unit``, the CRS unit of ``a``'s cloud, has a known length) so it is saved once."""
    m = {
        "id": mid,
        **distance(a, b, scales, models),
        "unit": a["unit"],
        "world_a": a["world"],
        "world_b": b["world"],
        "cloud_a": a["cloud"],
        "cloud_b": b["cloud"],
    }
    if unit["metres"]:
        m["metres_per_unit"] = unit["metres"]
        for k in ("horizontal", "vertical", "slope"):
            m[f"{k}_m"] = m[k] * unit["metres"]
    return m


def measurement_label(m: dict) -> str:
    """What render writes beside a measurement's line: the 3D distance with three decimals in the
    CRS unit (``12.345 m``, ``40.502 ftUS``; no unit when the CRS has none). A damaged record (a
    hand-edited interaction.json) gets ``?``: the overlay is built in the service's loop."""
    try:
        return f"{float(m['slope']):.3f} {unit_symbol(m.get('unit'))}".rstrip()
    except (KeyError, TypeError, ValueError, AttributeError):
        return "?"
