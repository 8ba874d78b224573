"""Checks and log text shared by the interaction service's API commands and key actions.

Why one place: a point, a pivot, a ray's origin and a teleport target all arrive as untrusted
JSON (or a binding's numbers), and every command must reject them with the same plain message
(a ValueError becomes the command's error reply) instead of failing deep inside numpy.
"""

from __future__ import annotations

import numpy as np


def vec3(v, what: str) -> np.ndarray:
    """``v`` as three finite float64, or a ValueError that names ``what``."""
    try:
        a = np.asarray([float(x) for x in v], np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be three numbers.") from None
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{what} must be three finite numbers.")
    return a


def fmt_point(p) -> str:
    """A point for a log line or an error message: (x, y, z) to the millimetre."""
    return "(" + ", ".join(f"{float(v):.3f}" for v in p) + ")"


def clouds_named(cloud, count: int) -> list[int]:
    """The clouds a request means: every one of ``count`` for None, else the one it names."""
    if cloud is None:
        return list(range(count))
    c = int(cloud)
    if not 0 <= c < count:
        raise ValueError(f"there is no cloud {cloud} (this run has {count}: 0..{count - 1}).")
    return [c]
