"""A procedural urban LiDAR scene, streamed to LAS/LAZ: test data of any size with real structure.

Why procedural and not noise: the kd-tree builder, LoD selection and renderer behave very
differently on flat random points than on what an airborne survey produces (2.5D terrain, vertical
walls, thin wires, dense canopies, big empty roofs), so benchmarks and visual checks need a scene
that has all of them, at UTM-scale coordinates (where float32 jitter bites), of any size.

The layout (streets, lots, buildings, trees, poles, wires) comes from the seed and the point count
alone; points are then drawn in fixed-size *blocks*, each from its own RNG stream
``(seed, block index)``, so the output is byte-identical for a seed whatever ``chunk`` is, and a
block never depends on the points before it: memory stays at one write chunk for any N.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable

import laspy
import numpy as np

from services.loader.synth_layout import build_scene
from services.loader.synth_sampling import sample_block
from services.runtime.errors import UserError

BLOCK = 1 << 18  # points per RNG block (fixed: output independent of chunk size)
DEFAULT_ORIGIN = (500000.0, 5400000.0, 250.0)  # UTM 32N, central Europe; H = mean terrain height
DENSITY = 20.0  # points per square metre of ground: a typical urban ALS survey
EPSG = 32632
WKT_32632 = (
    'PROJCS["WGS 84 / UTM zone 32N",GEOGCS["WGS 84",DATUM["WGS_1984",SPHEROID["WGS 84",6378137,'
    '298.257223563,AUTHORITY["EPSG","7030"]],AUTHORITY["EPSG","6326"]],PRIMEM["Greenwich",0,'
    'AUTHORITY["EPSG","8901"]],UNIT["degree",0.0174532925199433,AUTHORITY["EPSG","9122"]],'
    'AUTHORITY["EPSG","4326"]],PROJECTION["Transverse_Mercator"],PARAMETER["latitude_of_origin",0],'
    'PARAMETER["central_meridian",9],PARAMETER["scale_factor",0.9996],PARAMETER["false_easting",500000],'
    'PARAMETER["false_northing",0],UNIT["metre",1,AUTHORITY["EPSG","9001"]],AXIS["Easting",EAST],'
    'AXIS["Northing",NORTH],AUTHORITY["EPSG","32632"]]'
)
#: GeoKeyDirectory for EPSG:32632 (projected, pixel-is-area, metres): what LAS 1.2 readers look for.
GEOKEYS_32632 = (1, 1, 0, 4, 1024, 0, 1, 1, 1025, 0, 1, 1, 3072, 0, 1, EPSG, 3076, 0, 1, 9001)


def crs_vlrs() -> list[laspy.VLR]:
    """WKT (2112) and GeoTIFF keys (34735): readers of LAS 1.2 use the keys, newer ones the WKT."""
    return [
        laspy.VLR("LASF_Projection", 34735, "GeoKeyDirectoryTag", np.asarray(GEOKEYS_32632, dtype="<u2").tobytes()),
        laspy.VLR("LASF_Projection", 2112, "OGC WKT", WKT_32632.encode() + b"\0"),
    ]


def scene_side(n_points: int) -> float:
    """Side of the square area (m): constant density, at least one street block wide."""
    return max(120.0, math.sqrt(max(n_points, 1) / DENSITY))


def synthesize(
    path: str,
    n_points: int,
    seed: int = 0,
    chunk: int = 1_000_000,
    point_format: int = 3,
    scale: float = 0.001,
    origin: tuple[float, float, float] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> dict:
    """Write ``n_points`` points of a synthetic town to ``path`` (.las or .laz); returns a summary.

    ``progress(done, total)`` is called after every block. Memory holds one block of
    :data:`BLOCK` points whatever N; ``chunk`` only caps the size of one write.
    """
    if n_points < 1:
        raise UserError(f"--points must be at least 1 (got {n_points}).")
    if chunk < 1:
        raise UserError(f"--chunk must be at least 1 (got {chunk}).")
    if not scale > 0:
        raise UserError(f"--scale must be positive (got {scale}).")
    if point_format not in (0, 1, 2, 3, 6, 7, 8):
        raise UserError(f"--point-format {point_format} is not supported (use 0-3 or 6-8).")
    ext = os.path.splitext(path)[1].lower()
    if ext not in (".las", ".laz"):
        raise UserError(f"{path}: the output must end in .las or .laz.")
    origin = tuple(float(v) for v in (origin or DEFAULT_ORIGIN))
    side = scene_side(n_points)
    scene = build_scene(seed, side, origin[2])
    if side / scale > 2**31 - 1 or (scene.z_max - scene.z_min + 200) / scale > 2**31 - 1:
        raise UserError(f"a {side:.0f} m scene does not fit the 32-bit grid at scale {scale}; use a coarser --scale.")

    header = laspy.LasHeader(point_format=point_format, version="1.4" if point_format >= 6 else "1.2")
    header.scales = np.array([scale] * 3)
    header.offsets = np.array([math.floor(origin[0]), math.floor(origin[1]), math.floor(origin[2] - 100.0)])
    header.system_identifier = "pcvr synth"
    header.generating_software = f"pcvr synth seed={seed}"
    header.vlrs.extend(crs_vlrs())
    fmt = header.point_format
    dims = set(fmt.dimension_names)
    shift = np.asarray(origin) - header.offsets  # scene coordinates are relative to origin

    tmp = f"{path}.tmp-{os.getpid()}"
    done = 0
    try:
        backend = laspy.LazBackend.LazrsParallel if ext == ".laz" else None  # all cores compress
        with laspy.open(tmp, mode="w", header=header, do_compress=(ext == ".laz"), laz_backend=backend) as writer:
            for block in range((n_points + BLOCK - 1) // BLOCK):
                n = min(BLOCK, n_points - block * BLOCK)
                rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, block])))
                rec = _records(sample_block(scene, rng, n), fmt, dims, shift, scale, block * BLOCK)
                for lo in range(0, n, chunk):  # chunk < BLOCK: smaller writes, same points
                    writer.write_points(laspy.PackedPointRecord(rec[lo : lo + chunk], fmt))
                done += n
                if progress:
                    progress(done, n_points)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return {
        "path": path,
        "points": done,
        "side_m": side,
        "seed": seed,
        "point_format": point_format,
        "buildings": len(scene.buildings),
        "trees": len(scene.trees),
        "poles": len(scene.poles),
    }


def _records(pts: dict, fmt, dims: set, shift: np.ndarray, scale: float, first_index: int) -> np.ndarray:
    """Scene columns -> packed LAS records: quantized and bit-packed here (laspy's sub-field
    setters cost more than the whole scene sampling)."""
    n = len(pts["x"])
    rec = np.zeros(n, fmt.dtype())
    for axis, name in enumerate("xyz"):
        rec[name.upper()] = np.rint((pts[name] + shift[axis]) * (1.0 / scale))
    rec["intensity"] = pts["intensity"]
    ret, nret = pts["return_number"], pts["number_of_returns"]
    if fmt.id >= 6:
        rec["bit_fields"] = ret | (nret << 4)
        rec["classification"] = pts["classification"]
        rec["scan_angle"] = np.rint(pts["scan_angle"] * (1 / 0.006))
    else:
        rec["bit_fields"] = ret | (nret << 3)
        rec["raw_classification"] = pts["classification"]
        rec["scan_angle_rank"] = pts["scan_angle"]
    rec["point_source_id"] = pts["strip"]
    if "gps_time" in dims:
        # 200 kHz pulse rate: time follows the point index, so it is monotonic over the file
        rec["gps_time"] = 3.0e8 + (first_index + np.arange(n)) * 5e-6
    if "red" in dims:
        rec["red"], rec["green"], rec["blue"] = pts["red"], pts["green"], pts["blue"]
    if "nir" in dims:
        rec["nir"] = pts["nir"]
    return rec
