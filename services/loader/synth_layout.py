"""The layout of a `pcvr synth` town: terrain, street grid, buildings, trees, poles and wires.

Why drawn before any point, from the seed and the side alone: points are sampled in blocks, each
from its own RNG stream, and every block must see the same town; so the layout is a handful of
small arrays (footprints, wall and roof surfaces, tree and pole positions) plus the pick tables
that turn a weighted choice among them into one gather, shared read-only by every block.
"""

from __future__ import annotations

import math

import numpy as np

STREET, BLOCK_M = 14.0, 80.0  # street width and street-grid pitch (m); a block holds 2 x 2 lots
LOT = (BLOCK_M - STREET) / 2
ASPHALT, GRASS = np.array([[95, 95, 100]], np.uint8), np.array([[85, 125, 60]], np.uint8)
GROUND, LOW_VEG, MED_VEG, HIGH_VEG, BUILDING, WIRE, POLE = 2, 3, 4, 5, 6, 14, 15
#: share of the points per feature (airborne surveys see mostly ground and roofs)
CLASS_FRACTIONS = {
    "ground": 0.48,
    "building": 0.30,
    "crown": 0.14,
    "trunk": 0.01,
    "bush": 0.04,
    "pole": 0.015,
    "wire": 0.015,
}


#: ground cells of the scan order are at least one street-grid pitch wide, so every one has a
#: street across it and ground drawn in a cell is never left under a roof
SCAN_CELL_M = BLOCK_M


def scan_levels(side: float) -> int:
    """Levels of the ground's Z-order grid: 2^L x 2^L cells of at least :data:`SCAN_CELL_M`."""
    return max(0, min(15, int(math.floor(math.log2(max(side / SCAN_CELL_M, 1.0))))))


def z_order(x: np.ndarray, y: np.ndarray, side: float) -> np.ndarray:
    """The position along the Z-order (Morton) curve of 2^16 x 2^16 cells over the scene: the
    order a scan-ordered town draws its features in (a coarser grid's order is its prefix)."""

    def spread(v):
        v = v.astype(np.uint64) & np.uint64(0xFFFF)
        for shift, mask in ((8, 0x00FF00FF), (4, 0x0F0F0F0F), (2, 0x33333333), (1, 0x55555555)):
            v = (v | (v << np.uint64(shift))) & np.uint64(mask)
        return v

    q = lambda a: np.clip(np.floor(np.asarray(a, np.float64) / side * 65536.0), 0, 65535)  # noqa: E731
    return spread(q(x)) | (spread(q(y)) << np.uint64(1))


class Scene:
    """Everything drawn from the seed before any point: small arrays, independent of N's blocks.

    Every feature table is in Z-order of its position, so that a scan-ordered town (a point's
    feature drawn at the point's place along the curve) reads nearby rows for nearby points."""

    def __init__(self, seed: int, side: float, base_h: float):
        rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, 0x5CE7E])))
        self.side = side
        # terrain: a few long-wavelength sinusoids (smooth, cheap, no seams between blocks)
        k = 2 * np.pi / rng.uniform(150, 900, 6)
        ang = rng.uniform(0, 2 * np.pi, 6)
        self.terrain = (rng.uniform(0.5, 4.0, 6), k * np.cos(ang), k * np.sin(ang), rng.uniform(0, 2 * np.pi, 6))
        self.z_min, self.z_max = -30.0, 90.0  # relative to the origin height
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
        rect = np.full((4, self.nlots, self.nlots), -1.0)  # footprint per lot (empty: -1)
        rect[:, ix, iy] = np.stack([x0, y0, x1, y1])
        self.rect_x0, self.rect_y0, self.rect_x1, self.rect_y1 = (r.ravel() for r in rect)
        self.wall_rgb = rng.choice(
            np.array([[200, 190, 170], [170, 160, 150], [225, 215, 190], [150, 110, 90], [205, 205, 210]]), nbld
        )
        self.roof_rgb = np.where(
            gable[:, None],
            rng.choice(np.array([[150, 60, 45], [120, 70, 55], [90, 90, 95]]), nbld),
            rng.choice(np.array([[110, 110, 110], [140, 135, 125], [80, 85, 80]]), nbld),
        )
        self._surfaces(x0, y0, x1, y1, zb, h, gable)
        self.scan_levels = scan_levels(side)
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
                o.append((ax, ay, zb[b]))
                u.append((bx - ax, by - ay, 0))
                v.append((0, 0, h[b]))
                tri.append(False)
                bid.append(b)
                roof.append(False)
            if gable[b]:  # ridge along x at mid-y: two slopes and two gable triangles
                ym = (y0[b] + y1[b]) / 2
                for ya in (y0[b], y1[b]):
                    o.append((x0[b], ya, top[b]))
                    u.append((x1[b] - x0[b], 0, 0))
                    v.append((0, ym - ya, ridge[b]))
                    tri.append(False)
                    bid.append(b)
                    roof.append(True)
                for xa in (x0[b], x1[b]):
                    o.append((xa, y0[b], top[b]))
                    u.append((0, y1[b] - y0[b], 0))
                    v.append((0, ym - y0[b], ridge[b]))
                    tri.append(True)
                    bid.append(b)
                    roof.append(False)
            else:
                o.append((x0[b], y0[b], top[b]))
                u.append((x1[b] - x0[b], 0, 0))
                v.append((0, y1[b] - y0[b], 0))
                tri.append(False)
                bid.append(b)
                roof.append(True)
        self.s_o, self.s_u, self.s_v = (np.asarray(a, dtype=np.float64).reshape(-1, 3) for a in (o, u, v))
        self.s_tri, self.s_bid, self.s_roof = np.asarray(tri, bool), np.asarray(bid, np.int64), np.asarray(roof, bool)
        along = np.argsort(z_order(self.s_o[:, 0], self.s_o[:, 1], self.side), kind="stable")
        self.s_o, self.s_u, self.s_v = self.s_o[along], self.s_u[along], self.s_v[along]
        self.s_tri, self.s_bid, self.s_roof = self.s_tri[along], self.s_bid[along], self.s_roof[along]
        area = np.linalg.norm(np.cross(self.s_u, self.s_v), axis=1) * np.where(self.s_tri, 0.5, 1.0)
        area *= np.where(self.s_roof, 1.0, 0.35)  # a scanner overhead sees walls obliquely
        self.s_pick = _pick_table(area)
        self.s_table = np.concatenate([self.s_o, self.s_u, self.s_v, self.s_tri[:, None]], axis=1)
        self.s_rgb = np.where(self.s_roof[:, None], self.roof_rgb[self.s_bid], self.wall_rgb[self.s_bid]).astype(
            np.uint8
        )
        self.s_inten = np.where(self.s_roof, 14000.0, 26000.0).astype(np.float32)

    def _trees(self, rng, park, nb) -> None:
        pts = []
        for bx, by in zip(*np.nonzero(park)):  # parks: scattered trees and bushes
            n = rng.poisson(40)
            pts.append(
                np.stack(
                    [
                        bx * BLOCK_M + STREET + rng.uniform(2, BLOCK_M - STREET - 2, n),
                        by * BLOCK_M + STREET + rng.uniform(2, BLOCK_M - STREET - 2, n),
                    ],
                    1,
                )
            )
        along = np.arange(STREET + 4.5, nb * BLOCK_M, 9.0)  # street trees on the kerb
        for i in range(nb):
            x = np.full(len(along), i * BLOCK_M + STREET + 2.0)
            pts.append(np.stack([x, along], 1)[rng.random(len(along)) < 0.6])
        xy = np.concatenate(pts) if pts else np.zeros((0, 2))
        xy = xy[(xy[:, 0] < self.side) & (xy[:, 1] < self.side)]
        n = len(xy)
        zg = self.height(xy[:, 0], xy[:, 1])
        r = rng.uniform(1.8, 4.5, n)
        trunk = rng.uniform(1.5, 4.0, n)
        along = np.argsort(z_order(xy[:, 0], xy[:, 1], self.side), kind="stable")
        self.trees = np.stack([xy[:, 0], xy[:, 1], zg, trunk, r], 1)[along]
        self.tree_pick = _pick_table(r[along] ** 2)
        self.tree_rgb = rng.uniform([40, 80, 30], [90, 140, 70], (n, 3)).astype(np.uint8)[along]
        bushes = [
            np.stack(
                [
                    bx * BLOCK_M + STREET + rng.uniform(1, BLOCK_M - STREET - 1, 60),
                    by * BLOCK_M + STREET + rng.uniform(1, BLOCK_M - STREET - 1, 60),
                ],
                1,
            )
            for bx, by in zip(*np.nonzero(park))
        ]
        bxy = np.concatenate(bushes) if bushes else xy[:0]
        bxy = bxy[(bxy[:, 0] < self.side) & (bxy[:, 1] < self.side)]
        self.bushes = np.stack(
            [bxy[:, 0], bxy[:, 1], self.height(bxy[:, 0], bxy[:, 1]), rng.uniform(0.4, 1.2, len(bxy))], 1
        )
        self.bushes = self.bushes[np.argsort(z_order(self.bushes[:, 0], self.bushes[:, 1], self.side), kind="stable")]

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
        self.poles = self.poles[np.argsort(z_order(self.poles[:, 0], self.poles[:, 1], self.side), kind="stable")]
        self.wires = self.wires[np.argsort(z_order(self.wires[:, 0], self.wires[:, 1], self.side), kind="stable")]


def _pick_table(weights: np.ndarray, size: int = 1 << 16) -> np.ndarray:
    """Index table with entries in proportion to ``weights``: a weighted draw becomes one gather
    (searchsorted over the cumulative weights was the slowest line of the generator)."""
    if len(weights) == 0:
        return np.zeros(0, np.int32)
    reps = np.maximum(1, np.rint(weights / weights.sum() * size)).astype(np.int64)
    return np.repeat(np.arange(len(weights), dtype=np.int32), reps)


def build_scene(seed: int, side: float, base_h: float) -> Scene:
    return Scene(seed, side, base_h)
