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
from typing import Callable

import laspy
import numpy as np

from services.errors import UserError


BLOCK = 1 << 18                 # points per RNG block (fixed: output independent of chunk size)
DEFAULT_ORIGIN = (500000.0, 5400000.0, 250.0)    # UTM 32N, central Europe; H = mean terrain height
DENSITY = 20.0                  # points per square metre of ground: a typical urban ALS survey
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
        laspy.VLR("LASF_Projection", 34735, "GeoKeyDirectoryTag",
                  np.asarray(GEOKEYS_32632, dtype="<u2").tobytes()),
        laspy.VLR("LASF_Projection", 2112, "OGC WKT", WKT_32632.encode() + b"\0"),
    ]


def scene_side(n_points: int) -> float:
    """Side of the square area (m): constant density, at least one street block wide."""
    return max(120.0, math.sqrt(max(n_points, 1) / DENSITY))


def synthesize(path: str, n_points: int, seed: int = 0, chunk: int = 1_000_000, point_format: int = 3,
               scale: float = 0.001, origin: tuple[float, float, float] | None = None,
               progress: Callable[[int, int], None] | None = None) -> dict:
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
    shift = np.asarray(origin) - header.offsets        # scene coordinates are relative to origin

    tmp = f"{path}.tmp-{os.getpid()}"
    done = 0
    try:
        backend = laspy.LazBackend.LazrsParallel if ext == ".laz" else None   # all cores compress
        with laspy.open(tmp, mode="w", header=header, do_compress=(ext == ".laz"), laz_backend=backend) as writer:
            for block in range((n_points + BLOCK - 1) // BLOCK):
                n = min(BLOCK, n_points - block * BLOCK)
                rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, block])))
                rec = _records(sample_block(scene, rng, n), fmt, dims, shift, scale, block * BLOCK)
                for lo in range(0, n, chunk):            # chunk < BLOCK: smaller writes, same points
                    writer.write_points(laspy.PackedPointRecord(rec[lo:lo + chunk], fmt))
                done += n
                if progress:
                    progress(done, n_points)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return {"path": path, "points": done, "side_m": side, "seed": seed, "point_format": point_format,
            "buildings": len(scene.buildings), "trees": len(scene.trees), "poles": len(scene.poles)}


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


# --------------------------------------------------------------------------- the scene
STREET, BLOCK_M = 14.0, 80.0     # street width and street-grid pitch (m); a block holds 2 x 2 lots
LOT = (BLOCK_M - STREET) / 2
ASPHALT, GRASS = np.array([[95, 95, 100]], np.uint8), np.array([[85, 125, 60]], np.uint8)
GROUND, LOW_VEG, MED_VEG, HIGH_VEG, BUILDING, WIRE, POLE = 2, 3, 4, 5, 6, 14, 15
#: share of the points per feature (airborne surveys see mostly ground and roofs)
CLASS_FRACTIONS = {"ground": 0.48, "building": 0.30, "crown": 0.14, "trunk": 0.01, "bush": 0.04,
                   "pole": 0.015, "wire": 0.015}


class Scene:
    """Everything drawn from the seed before any point: small arrays, independent of N's blocks."""

    def __init__(self, seed: int, side: float, base_h: float):
        rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, 0x5CE7E])))
        self.side = side
        # terrain: a few long-wavelength sinusoids (smooth, cheap, no seams between blocks)
        k = 2 * np.pi / rng.uniform(150, 900, 6)
        ang = rng.uniform(0, 2 * np.pi, 6)
        self.terrain = (rng.uniform(0.5, 4.0, 6), k * np.cos(ang), k * np.sin(ang), rng.uniform(0, 2 * np.pi, 6))
        self.z_min, self.z_max = -30.0, 90.0     # relative to the origin height
        nb = max(1, int(math.ceil(side / BLOCK_M)))
        self.nlots = 2 * nb
        park = rng.random((nb, nb)) < 0.15
        lot_park = np.repeat(np.repeat(park, 2, 0), 2, 1)
        has = (rng.random((self.nlots, self.nlots)) < 0.75) & ~lot_park
        ix, iy = np.nonzero(has)
        lo_x = (ix // 2) * BLOCK_M + STREET + (ix % 2) * LOT
        lo_y = (iy // 2) * BLOCK_M + STREET + (iy % 2) * LOT
        m = rng.uniform(4.0, 8.0, (4, len(ix)))
        x0, y0, x1, y1 = lo_x + m[0], lo_y + m[1], lo_x + LOT - m[2], lo_y + LOT - m[3]
        keep = (x1 <= side) & (y1 <= side)
        ix, iy, x0, y0, x1, y1 = (a[keep] for a in (ix, iy, x0, y0, x1, y1))
        nbld = len(ix)
        tall = rng.random(nbld) < 0.12
        h = np.where(tall, rng.uniform(20, 45, nbld), rng.uniform(5, 13, nbld))
        gable = (~tall) & (rng.random(nbld) < 0.5)
        zb = self.height((x0 + x1) / 2, (y0 + y1) / 2) - 0.5
        self.buildings = np.stack([x0, y0, x1, y1, zb, h], axis=1)
        rect = np.full((4, self.nlots, self.nlots), -1.0)              # footprint per lot (empty: -1)
        rect[:, ix, iy] = np.stack([x0, y0, x1, y1])
        self.rect_x0, self.rect_y0, self.rect_x1, self.rect_y1 = (r.ravel() for r in rect)
        self.wall_rgb = rng.choice(np.array([[200, 190, 170], [170, 160, 150], [225, 215, 190], [150, 110, 90],
                                             [205, 205, 210]]), nbld)
        self.roof_rgb = np.where(gable[:, None], rng.choice(np.array([[150, 60, 45], [120, 70, 55], [90, 90, 95]]), nbld),
                                 rng.choice(np.array([[110, 110, 110], [140, 135, 125], [80, 85, 80]]), nbld))
        self._surfaces(x0, y0, x1, y1, zb, h, gable)
        self._trees(rng, park, nb)
        self._poles(rng, nb)

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Terrain height (m above the origin); sin in float32: cm accuracy is plenty, 3x faster."""
        amp, kx, ky, ph = self.terrain
        z = np.zeros(np.shape(x), np.float32)
        for a, u, v, p in zip(amp, kx, ky, ph):
            z += np.float32(a) * np.sin((u * x + v * y + p).astype(np.float32))
        return z.astype(np.float64)

    def _surfaces(self, x0, y0, x1, y1, zb, h, gable) -> None:
        """Walls and roofs as parallelograms/triangles (origin, edge u, edge v, triangle flag)."""
        o, u, v, tri, bid, roof = [], [], [], [], [], []
        top = zb + h
        ridge = np.where(gable, np.minimum(x1 - x0, y1 - y0) * 0.35, 0.0)
        for b in range(len(x0)):
            c = [(x0[b], y0[b]), (x1[b], y0[b]), (x1[b], y1[b]), (x0[b], y1[b])]
            for i in range(4):
                (ax, ay), (bx, by) = c[i], c[(i + 1) % 4]
                o.append((ax, ay, zb[b])); u.append((bx - ax, by - ay, 0)); v.append((0, 0, h[b]))
                tri.append(False); bid.append(b); roof.append(False)
            if gable[b]:     # ridge along x at mid-y: two slopes and two gable triangles
                ym, rz = (y0[b] + y1[b]) / 2, top[b] + ridge[b]
                for ya in (y0[b], y1[b]):
                    o.append((x0[b], ya, top[b])); u.append((x1[b] - x0[b], 0, 0)); v.append((0, ym - ya, ridge[b]))
                    tri.append(False); bid.append(b); roof.append(True)
                for xa in (x0[b], x1[b]):
                    o.append((xa, y0[b], top[b])); u.append((0, y1[b] - y0[b], 0)); v.append((0, ym - y0[b], ridge[b]))
                    tri.append(True); bid.append(b); roof.append(False)
            else:
                o.append((x0[b], y0[b], top[b])); u.append((x1[b] - x0[b], 0, 0)); v.append((0, y1[b] - y0[b], 0))
                tri.append(False); bid.append(b); roof.append(True)
        self.s_o, self.s_u, self.s_v = (np.asarray(a, dtype=np.float64).reshape(-1, 3) for a in (o, u, v))
        self.s_tri, self.s_bid, self.s_roof = np.asarray(tri, bool), np.asarray(bid, np.int64), np.asarray(roof, bool)
        area = np.linalg.norm(np.cross(self.s_u, self.s_v), axis=1) * np.where(self.s_tri, 0.5, 1.0)
        area *= np.where(self.s_roof, 1.0, 0.35)      # a scanner overhead sees walls obliquely
        self.s_pick = _pick_table(area)
        self.s_table = np.concatenate([self.s_o, self.s_u, self.s_v, self.s_tri[:, None]], axis=1)
        self.s_rgb = np.where(self.s_roof[:, None], self.roof_rgb[self.s_bid], self.wall_rgb[self.s_bid]).astype(np.uint8)
        self.s_inten = np.where(self.s_roof, 14000.0, 26000.0).astype(np.float32)

    def _trees(self, rng, park, nb) -> None:
        pts = []
        for bx, by in zip(*np.nonzero(park)):        # parks: scattered trees and bushes
            n = rng.poisson(40)
            pts.append(np.stack([bx * BLOCK_M + STREET + rng.uniform(2, BLOCK_M - STREET - 2, n),
                                 by * BLOCK_M + STREET + rng.uniform(2, BLOCK_M - STREET - 2, n)], 1))
        along = np.arange(STREET + 4.5, nb * BLOCK_M, 9.0)       # street trees on the kerb
        for i in range(nb):
            x = np.full(len(along), i * BLOCK_M + STREET + 2.0)
            pts.append(np.stack([x, along], 1)[rng.random(len(along)) < 0.6])
        xy = np.concatenate(pts) if pts else np.zeros((0, 2))
        xy = xy[(xy[:, 0] < self.side) & (xy[:, 1] < self.side)]
        n = len(xy)
        zg = self.height(xy[:, 0], xy[:, 1])
        r = rng.uniform(1.8, 4.5, n)
        trunk = rng.uniform(1.5, 4.0, n)
        self.trees = np.stack([xy[:, 0], xy[:, 1], zg, trunk, r], 1)
        self.tree_pick = _pick_table(r * r)
        self.tree_rgb = rng.uniform([40, 80, 30], [90, 140, 70], (n, 3)).astype(np.uint8)
        bushes = [np.stack([bx * BLOCK_M + STREET + rng.uniform(1, BLOCK_M - STREET - 1, 60),
                            by * BLOCK_M + STREET + rng.uniform(1, BLOCK_M - STREET - 1, 60)], 1)
                  for bx, by in zip(*np.nonzero(park))]
        bxy = np.concatenate(bushes) if bushes else xy[:0]
        bxy = bxy[(bxy[:, 0] < self.side) & (bxy[:, 1] < self.side)]
        self.bushes = np.stack([bxy[:, 0], bxy[:, 1], self.height(bxy[:, 0], bxy[:, 1]),
                                rng.uniform(0.4, 1.2, len(bxy))], 1)

    def _poles(self, rng, nb) -> None:
        """Utility poles on the west kerb of every north-south street; two conductors per span."""
        ys = np.arange(5.0, min(nb * BLOCK_M, self.side), 32.0)
        poles, wires = [], []
        for i in range(nb):
            x = i * BLOCK_M + 1.2
            if x >= self.side:
                break
            first = len(poles)
            for y in ys:
                poles.append((x, y, float(self.height(np.array(x), np.array(y))), 9.0))
            for j in range(first, len(poles) - 1):
                (ax, ay, az, ah), (bx_, by_, bz, bh) = poles[j], poles[j + 1]
                for dx, dz in ((-0.45, -0.3), (0.45, -0.3)):
                    wires.append((ax + dx, ay, az + ah + dz, bx_ + dx, by_, bz + bh + dz))
        self.poles = np.asarray(poles, dtype=np.float64).reshape(-1, 4)
        self.wires = np.asarray(wires, dtype=np.float64).reshape(-1, 6)


def _pick_table(weights: np.ndarray, size: int = 1 << 16) -> np.ndarray:
    """Index table with entries in proportion to ``weights``: a weighted draw becomes one gather
    (searchsorted over the cumulative weights was the slowest line of the generator)."""
    if len(weights) == 0:
        return np.zeros(0, np.int32)
    reps = np.maximum(1, np.rint(weights / weights.sum() * size)).astype(np.int64)
    return np.repeat(np.arange(len(weights), dtype=np.int32), reps)


def build_scene(seed: int, side: float, base_h: float) -> Scene:
    return Scene(seed, side, base_h)


def _uint16(a: np.ndarray) -> np.ndarray:
    return np.clip(a, 0, 65535).astype(np.uint16)


def _ground(s: Scene, rng, n: int) -> dict:
    xs, ys, st = [], [], []
    got = 0
    while got < n:                              # reject points under roofs (nobody measures those)
        m = int((n - got) * 1.4) + 16
        x, y = rng.random(m) * s.side, rng.random(m) * s.side
        bx, by = np.floor(x * (1 / BLOCK_M)), np.floor(y * (1 / BLOCK_M))
        fx, fy = x - bx * BLOCK_M, y - by * BLOCK_M
        lot = ((bx * 2 + (fx >= STREET + LOT)) * s.nlots + (by * 2 + (fy >= STREET + LOT))).astype(np.intp)
        lot = np.minimum(lot, len(s.rect_x0) - 1)
        out = ~((x >= s.rect_x0[lot]) & (x < s.rect_x1[lot]) & (y >= s.rect_y0[lot]) & (y < s.rect_y1[lot]))
        xs.append(x[out]); ys.append(y[out]); st.append(((fx < STREET) | (fy < STREET))[out])
        got += len(xs[-1])
    x, y, street = (np.concatenate(a)[:n] for a in (xs, ys, st))
    return {"x": x, "y": y, "z": s.height(x, y) + rng.standard_normal(n, np.float32) * 0.03, "cls": GROUND,
            "rgb": np.where(street[:, None], ASPHALT, GRASS), "inten": np.where(street, np.float32(9000), np.float32(21000))}


def _buildings(s: Scene, rng, n: int) -> dict:
    k = s.s_pick[rng.integers(0, len(s.s_pick), n)]
    t = s.s_table[k]                                # one gather: origin, edge u, edge v, triangle flag
    a, b = rng.random((2, n))
    fold = (t[:, 9] > 0) & (a + b > 1)              # triangles: fold the far half of the square back
    a, b = np.where(fold, 1 - a, a), np.where(fold, 1 - b, b)
    x, y, z = (t[:, i] + a * t[:, 3 + i] + b * t[:, 6 + i] for i in range(3))
    return {"x": x, "y": y, "z": z + rng.standard_normal(n, np.float32) * 0.02, "cls": BUILDING,
            "rgb": s.s_rgb[k], "inten": s.s_inten[k]}


def _crowns(s: Scene, rng, n: int) -> dict:
    k = s.tree_pick[rng.integers(0, len(s.tree_pick), n)]
    t = s.trees[k]
    d = rng.standard_normal((n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True) + 1e-12
    r = t[:, 4] * (0.55 + 0.45 * np.sqrt(rng.random(n)))          # leaves throughout, denser outside
    cz = t[:, 2] + t[:, 3] + t[:, 4] * 1.1
    return {"x": t[:, 0] + d[:, 0] * r, "y": t[:, 1] + d[:, 1] * r, "z": cz + d[:, 2] * r * 1.2,
            "cls": HIGH_VEG, "rgb": s.tree_rgb[k], "inten": np.float32(30000) * (np.float32(0.9) + np.float32(0.2) * rng.random(n, np.float32)),
            "nret": rng.integers(1, 5, n, dtype=np.uint8)}


def _trunks(s: Scene, rng, n: int) -> dict:
    t = s.trees[rng.integers(0, len(s.trees), n)]
    a = rng.uniform(0, 2 * np.pi, n)
    return {"x": t[:, 0] + 0.2 * np.cos(a), "y": t[:, 1] + 0.2 * np.sin(a),
            "z": t[:, 2] + rng.random(n) * (t[:, 3] + t[:, 4] * 0.5), "cls": MED_VEG,
            "rgb": np.array([[95, 70, 45]], np.uint8), "inten": np.float32(18000.0)}


def _bushes(s: Scene, rng, n: int) -> dict:
    b = s.bushes[rng.integers(0, len(s.bushes), n)]
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True) + 1e-12
    d[:, 2] = np.abs(d[:, 2])
    return {"x": b[:, 0] + d[:, 0] * b[:, 3], "y": b[:, 1] + d[:, 1] * b[:, 3], "z": b[:, 2] + d[:, 2] * b[:, 3],
            "cls": LOW_VEG, "rgb": np.array([[70, 120, 45]], np.uint8), "inten": np.float32(25000.0), "nret": rng.integers(1, 3, n)}


def _poles_pts(s: Scene, rng, n: int) -> dict:
    p = s.poles[rng.integers(0, len(s.poles), n)]
    a = rng.uniform(0, 2 * np.pi, n)
    return {"x": p[:, 0] + 0.13 * np.cos(a), "y": p[:, 1] + 0.13 * np.sin(a), "z": p[:, 2] + rng.random(n) * p[:, 3],
            "cls": POLE, "rgb": np.array([[120, 120, 125]], np.uint8), "inten": np.float32(16000.0)}


def _wires(s: Scene, rng, n: int) -> dict:
    w = s.wires[rng.integers(0, len(s.wires), n)]
    t = rng.random(n)
    p = w[:, :3] + t[:, None] * (w[:, 3:] - w[:, :3])
    return {"x": p[:, 0], "y": p[:, 1], "z": p[:, 2] - 0.7 * 4 * t * (1 - t), "cls": WIRE,
            "rgb": np.array([[40, 40, 45]], np.uint8), "inten": np.float32(6000.0), "nret": np.full(n, 2)}


FEATURES = {"ground": (_ground, None), "building": (_buildings, "s_pick"), "crown": (_crowns, "trees"),
            "trunk": (_trunks, "trees"), "bush": (_bushes, "bushes"), "pole": (_poles_pts, "poles"),
            "wire": (_wires, "wires")}


def sample_block(s: Scene, rng, n: int) -> dict:
    """``n`` points of the scene: per-feature counts from a multinomial, then each feature's sampler."""
    names = [k for k, (_, need) in FEATURES.items() if need is None or len(getattr(s, need))]
    p = np.array([CLASS_FRACTIONS[k] for k in names])
    counts = rng.multinomial(n, p / p.sum())
    parts = [FEATURES[k][0](s, rng, int(c)) for k, c in zip(names, counts) if c]
    sizes = [len(q["x"]) for q in parts]
    cat = lambda key, default=None, dim=(): np.concatenate(   # noqa: E731
        [np.broadcast_to(q.get(key, default), (m,) + dim) for q, m in zip(parts, sizes)])
    out = {"x": cat("x"), "y": cat("y"), "z": cat("z")}
    out["classification"] = np.repeat(np.array([q["cls"] for q in parts], np.uint8), sizes)
    jitter = rng.random(n, np.float32)           # one draw shared by colour, intensity and nir noise
    col = (cat("rgb", dim=(3,)).astype(np.float32) + (jitter[:, None] * np.float32(24) - np.float32(12))) * np.float32(257)
    col = np.clip(col, 0, 65535).astype(np.uint16)
    out["red"], out["green"], out["blue"] = col[:, 0], col[:, 1], col[:, 2]
    out["intensity"] = np.clip(cat("inten") * (np.float32(0.85) + np.float32(0.3) * jitter), 0, 65535).astype(np.uint16)
    nret = cat("nret", 1).astype(np.uint8)
    out["number_of_returns"] = nret
    out["return_number"] = np.minimum(rng.integers(1, 5, n, dtype=np.uint8), nret)
    veg = (out["classification"] >= LOW_VEG) & (out["classification"] <= HIGH_VEG)
    out["nir"] = np.where(veg, 48000, 15000).astype(np.uint16)
    strip = np.floor(out["x"] * (1 / 250.0))
    out["strip"] = (strip + 1).astype(np.uint16)
    out["scan_angle"] = np.clip((out["x"] - strip * 250.0 - 125.0) * (20.0 / 125.0), -90, 90)
    return out
