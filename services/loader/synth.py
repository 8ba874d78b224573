"""A procedural urban LiDAR scene, streamed to LAS/LAZ: test data of any size with real structure.

Why procedural and not noise: the kd-tree builder, LoD selection and renderer behave very
differently on flat random points than on what an airborne survey produces (2.5D terrain, vertical
walls, thin wires, dense canopies, big empty roofs), so benchmarks and visual checks need a scene
that has all of them, at UTM-scale coordinates (where float32 jitter bites), of any size.

The layout (streets, lots, buildings, trees, poles, wires) comes from the seed and the point count
alone; point ``i`` then depends on the seed and ``i`` only (:mod:`services.loader.synth_kernel`),
so the output is byte-identical for a seed whatever ``chunk`` is, memory stays at one block of
:data:`BLOCK` points for any N, and any range of points can be generated without the others:
`pcvr build synth:town?points=N` streams the very records this module writes to a file
(:mod:`services.loader.synth_source`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable

import laspy
import numpy as np

from services.loader.synth_layout import Scene, build_scene
from services.loader.synth_sampling import sample_records
from services.runtime.errors import UserError

BLOCK = 1 << 18  # points generated at once (memory bound; the output does not depend on it)
DEFAULT_ORIGIN = (500000.0, 5400000.0, 250.0)  # UTM 32N, central Europe; H = mean terrain height
DENSITY = 20.0  # points per square metre of ground: a typical urban ALS survey
#: the order of the points in the file: ``scan`` sweeps the town along a Z-order curve, as a
#: survey delivered strip by strip or tile by tile is ordered; ``random`` puts each point anywhere
#: (the worst case for a build, which no survey delivers)
ORDERS = ("scan", "random")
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


def check_arguments(n_points: int, scale: float, point_format: int) -> None:
    if n_points < 1:
        raise UserError(f"--points must be at least 1 (got {n_points}).")
    if not scale > 0:
        raise UserError(f"--scale must be positive (got {scale}).")
    if point_format not in (0, 1, 2, 3, 6, 7, 8):
        raise UserError(f"--point-format {point_format} is not supported (use 0-3 or 6-8).")


class Town:
    """One synthetic scene as LAS records: the header a file of it has, and any range of its points."""

    def __init__(
        self,
        n_points: int,
        seed: int = 0,
        point_format: int = 3,
        scale: float = 0.001,
        origin: tuple[float, float, float] | None = None,
        order: str = "scan",
    ):
        check_arguments(n_points, scale, point_format)
        if order not in ORDERS:
            raise UserError(f"--order {order!r} is not one of {', '.join(ORDERS)}.")
        self.n_points, self.seed, self.scale, self.order = int(n_points), int(seed), float(scale), order
        origin = tuple(float(v) for v in (origin or DEFAULT_ORIGIN))
        self.side = scene_side(n_points)
        self.scene: Scene = build_scene(seed, self.side, origin[2])
        if self.side / scale > 2**31 - 1 or (self.scene.z_max - self.scene.z_min + 200) / scale > 2**31 - 1:
            raise UserError(
                f"a {self.side:.0f} m scene does not fit the 32-bit grid at scale {scale}; use a coarser --scale."
            )
        header = laspy.LasHeader(point_format=point_format, version="1.4" if point_format >= 6 else "1.2")
        header.scales = np.array([scale] * 3)
        header.offsets = np.array([math.floor(origin[0]), math.floor(origin[1]), math.floor(origin[2] - 100.0)])
        header.system_identifier = "pcvr synth"
        header.generating_software = f"pcvr synth seed={seed}"
        header.vlrs.extend(crs_vlrs())
        self.header = header
        self.fmt = header.point_format
        self._dtype = self.fmt.dtype()
        self._shift = np.asarray(origin) - header.offsets  # scene coordinates are relative to origin

    def records(self, start: int, n: int) -> np.ndarray:
        """Packed LAS records of points ``start .. start + n``."""
        scan = self.order == "scan"
        return sample_records(
            self.scene, self.seed, start, n, self.n_points, scan, self._shift, self.scale, self._dtype
        )

    def records_at(self, indices: np.ndarray) -> np.ndarray:
        """Packed LAS records of the points numbered ``indices`` (the same records as in order)."""
        scan = self.order == "scan"
        return sample_records(
            self.scene, self.seed, 0, len(indices), self.n_points, scan, self._shift, self.scale, self._dtype, indices
        )


def synthesize(
    path: str,
    n_points: int,
    seed: int = 0,
    chunk: int = 1_000_000,
    point_format: int = 3,
    scale: float = 0.001,
    origin: tuple[float, float, float] | None = None,
    progress: Callable[[int, int], None] | None = None,
    order: str = "scan",
) -> dict:
    """Write ``n_points`` points of a synthetic town to ``path`` (.las or .laz); returns a summary.

    ``progress(done, total)`` is called after every block. Memory holds one block of
    :data:`BLOCK` points whatever N; ``chunk`` only caps the size of one write.
    """
    check_arguments(n_points, scale, point_format)
    if chunk < 1:
        raise UserError(f"--chunk must be at least 1 (got {chunk}).")
    ext = os.path.splitext(path)[1].lower()
    if ext not in (".las", ".laz"):
        raise UserError(f"{path}: the output must end in .las or .laz.")
    town = Town(n_points, seed, point_format, scale, origin, order)
    tmp = f"{path}.tmp-{os.getpid()}"
    done = 0
    try:
        backend = laspy.LazBackend.LazrsParallel if ext == ".laz" else None  # all cores compress
        with laspy.open(tmp, mode="w", header=town.header, do_compress=(ext == ".laz"), laz_backend=backend) as writer:
            for first in range(0, n_points, BLOCK):
                n = min(BLOCK, n_points - first)
                rec = town.records(first, n)
                for lo in range(0, n, chunk):  # chunk < BLOCK: smaller writes, same points
                    writer.write_points(laspy.PackedPointRecord(rec[lo : lo + chunk], town.fmt))
                done += n
                if progress:
                    progress(done, n_points)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    scene = town.scene
    return {
        "path": path,
        "points": done,
        "side_m": town.side,
        "seed": seed,
        "point_format": point_format,
        "buildings": len(scene.buildings),
        "trees": len(scene.trees),
        "poles": len(scene.poles),
    }
