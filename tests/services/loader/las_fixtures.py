"""Small LAS files written for tests: exact integer coordinates chosen by the test."""

from __future__ import annotations

import laspy
import numpy as np


def write_las(
    path, xyz_int, *, scale=(0.01, 0.01, 0.01), offset=(0.0, 0.0, 0.0), point_format=3, version="1.2", wkt=None, seed=0
):
    """Write integer grid coordinates (n, 3) plus deterministic attributes; returns the path."""
    xyz_int = np.asarray(xyz_int, np.int64)
    h = laspy.LasHeader(point_format=point_format, version=version)
    h.scales = np.asarray(scale, float)
    h.offsets = np.asarray(offset, float)
    if wkt:
        h.add_crs_wkt(wkt) if hasattr(h, "add_crs_wkt") else h.vlrs.append(laspy.vlrs.known.WktCoordinateSystemVlr(wkt))
    rec = laspy.ScaleAwarePointRecord.zeros(len(xyz_int), header=h)
    rec.X, rec.Y, rec.Z = xyz_int[:, 0], xyz_int[:, 1], xyz_int[:, 2]
    rng = np.random.default_rng(seed)
    n = len(xyz_int)
    rec.intensity = rng.integers(0, 65535, n, dtype=np.uint16)
    rec.classification = rng.integers(0, 19, n, dtype=np.uint8)
    rec.return_number = rng.integers(1, 4, n, dtype=np.uint8)
    rec.number_of_returns = np.full(n, 3, np.uint8)
    if "red" in rec.point_format.dimension_names:
        rec.red = rng.integers(0, 65535, n, dtype=np.uint16)
        rec.green = rng.integers(0, 65535, n, dtype=np.uint16)
        rec.blue = rng.integers(0, 65535, n, dtype=np.uint16)
    if "gps_time" in rec.point_format.dimension_names:
        rec.gps_time = rng.uniform(0, 1e6, n)
    with laspy.open(str(path), mode="w", header=h) as w:
        w.write_points(rec)
    return path


def terrain_xyz(n, seed=0, extent=200_000, base=(0, 0, 0)):
    """A rolling terrain on the integer grid: the shape of airborne LiDAR."""
    rng = np.random.default_rng(seed)
    x = rng.integers(0, extent, n)
    y = rng.integers(0, extent, n)
    z = (3000 * np.sin(x / 20000) * np.cos(y / 15000)).astype(np.int64) + rng.integers(0, 50, n)
    return np.stack([x + base[0], y + base[1], z + base[2]], axis=1)


def records(path):
    """Every point record of a LAS/LAZ file as one sorted structured array (for exact comparison)."""
    las = laspy.read(str(path))
    return np.sort(las.points.array, order=list(las.points.array.dtype.names))
