"""A dataset at UTM scale for the picking, measuring and scene tests: offsets of about 5e6 m, a 1 mm
grid, and two known points A and B among random ones, A above everything (a ray straight down
meets it first)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

OFFSET = (5_123_000.0, 5_987_000.0, 0.0)
SCALE = 0.001
# quantized integers of the two known points (world = int * 0.001 + offset)
A_INT = (123_456, 654_321, 151_234)  # 5_123_123.456, 5_987_654.321, 151.234: above everything
B_INT = (187_654, 612_345, 98_765)


def world(q) -> np.ndarray:
    return np.asarray(q, np.int64) * SCALE + np.asarray(OFFSET)


def build(d: Path) -> tuple[str, np.ndarray]:
    """LAS -> kd-tree -> Arrow in ``d``: the dataset's path and every point's integers."""
    import laspy

    from services.loader.build import build_dataset

    rng = np.random.default_rng(7)
    n = 6000
    ints = np.c_[rng.integers(100_000, 200_000, n), rng.integers(600_000, 700_000, n), rng.integers(90_000, 110_000, n)]
    ints = np.r_[ints, [A_INT, B_INT]]
    hdr = laspy.LasHeader(point_format=3, version="1.2")
    hdr.offsets, hdr.scales = np.array(OFFSET), np.array([SCALE] * 3)
    las = laspy.LasData(hdr)
    las.X, las.Y, las.Z = ints[:, 0], ints[:, 1], ints[:, 2]
    las.write(str(d / "utm.las"))
    build_dataset([str(d / "utm.las")], str(d / "utm.pcvr"), leaf_size=400)
    return str(d / "utm.pcvr"), ints
