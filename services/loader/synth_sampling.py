"""The points of a `pcvr synth` town: one sampler per feature, and the block that mixes them.

Why per feature: each kind of surface is scanned differently (ground under roofs is never hit,
crowns give several returns, wires sag), so each sampler draws positions and its own class,
colour, intensity and return counts; :func:`sample_block` splits a block's points among the
features by :data:`~services.loader.synth_layout.CLASS_FRACTIONS` and adds the per-point noise
and the survey columns (strip, scan angle, nir) every LAS reader expects.
"""

from __future__ import annotations

import numpy as np

from services.loader.synth_layout import (
    ASPHALT,
    BLOCK_M,
    BUILDING,
    CLASS_FRACTIONS,
    GRASS,
    GROUND,
    HIGH_VEG,
    LOT,
    LOW_VEG,
    MED_VEG,
    POLE,
    STREET,
    WIRE,
    Scene,
)


def _uint16(a: np.ndarray) -> np.ndarray:
    return np.clip(a, 0, 65535).astype(np.uint16)


def _ground(s: Scene, rng, n: int) -> dict:
    xs, ys, st = [], [], []
    got = 0
    while got < n:  # reject points under roofs (nobody measures those)
        m = int((n - got) * 1.4) + 16
        x, y = rng.random(m) * s.side, rng.random(m) * s.side
        bx, by = np.floor(x * (1 / BLOCK_M)), np.floor(y * (1 / BLOCK_M))
        fx, fy = x - bx * BLOCK_M, y - by * BLOCK_M
        lot = ((bx * 2 + (fx >= STREET + LOT)) * s.nlots + (by * 2 + (fy >= STREET + LOT))).astype(np.intp)
        lot = np.minimum(lot, len(s.rect_x0) - 1)
        out = ~((x >= s.rect_x0[lot]) & (x < s.rect_x1[lot]) & (y >= s.rect_y0[lot]) & (y < s.rect_y1[lot]))
        xs.append(x[out])
        ys.append(y[out])
        st.append(((fx < STREET) | (fy < STREET))[out])
        got += len(xs[-1])
    x, y, street = (np.concatenate(a)[:n] for a in (xs, ys, st))
    return {
        "x": x,
        "y": y,
        "z": s.height(x, y) + rng.standard_normal(n, np.float32) * 0.03,
        "cls": GROUND,
        "rgb": np.where(street[:, None], ASPHALT, GRASS),
        "inten": np.where(street, np.float32(9000), np.float32(21000)),
    }


def _buildings(s: Scene, rng, n: int) -> dict:
    k = s.s_pick[rng.integers(0, len(s.s_pick), n)]
    t = s.s_table[k]  # one gather: origin, edge u, edge v, triangle flag
    a, b = rng.random((2, n))
    fold = (t[:, 9] > 0) & (a + b > 1)  # triangles: fold the far half of the square back
    a, b = np.where(fold, 1 - a, a), np.where(fold, 1 - b, b)
    x, y, z = (t[:, i] + a * t[:, 3 + i] + b * t[:, 6 + i] for i in range(3))
    return {
        "x": x,
        "y": y,
        "z": z + rng.standard_normal(n, np.float32) * 0.02,
        "cls": BUILDING,
        "rgb": s.s_rgb[k],
        "inten": s.s_inten[k],
    }


def _crowns(s: Scene, rng, n: int) -> dict:
    k = s.tree_pick[rng.integers(0, len(s.tree_pick), n)]
    t = s.trees[k]
    d = rng.standard_normal((n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True) + 1e-12
    r = t[:, 4] * (0.55 + 0.45 * np.sqrt(rng.random(n)))  # leaves throughout, denser outside
    cz = t[:, 2] + t[:, 3] + t[:, 4] * 1.1
    return {
        "x": t[:, 0] + d[:, 0] * r,
        "y": t[:, 1] + d[:, 1] * r,
        "z": cz + d[:, 2] * r * 1.2,
        "cls": HIGH_VEG,
        "rgb": s.tree_rgb[k],
        "inten": np.float32(30000) * (np.float32(0.9) + np.float32(0.2) * rng.random(n, np.float32)),
        "nret": rng.integers(1, 5, n, dtype=np.uint8),
    }


def _trunks(s: Scene, rng, n: int) -> dict:
    t = s.trees[rng.integers(0, len(s.trees), n)]
    a = rng.uniform(0, 2 * np.pi, n)
    return {
        "x": t[:, 0] + 0.2 * np.cos(a),
        "y": t[:, 1] + 0.2 * np.sin(a),
        "z": t[:, 2] + rng.random(n) * (t[:, 3] + t[:, 4] * 0.5),
        "cls": MED_VEG,
        "rgb": np.array([[95, 70, 45]], np.uint8),
        "inten": np.float32(18000.0),
    }


def _bushes(s: Scene, rng, n: int) -> dict:
    b = s.bushes[rng.integers(0, len(s.bushes), n)]
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True) + 1e-12
    d[:, 2] = np.abs(d[:, 2])
    return {
        "x": b[:, 0] + d[:, 0] * b[:, 3],
        "y": b[:, 1] + d[:, 1] * b[:, 3],
        "z": b[:, 2] + d[:, 2] * b[:, 3],
        "cls": LOW_VEG,
        "rgb": np.array([[70, 120, 45]], np.uint8),
        "inten": np.float32(25000.0),
        "nret": rng.integers(1, 3, n),
    }


def _poles_pts(s: Scene, rng, n: int) -> dict:
    p = s.poles[rng.integers(0, len(s.poles), n)]
    a = rng.uniform(0, 2 * np.pi, n)
    return {
        "x": p[:, 0] + 0.13 * np.cos(a),
        "y": p[:, 1] + 0.13 * np.sin(a),
        "z": p[:, 2] + rng.random(n) * p[:, 3],
        "cls": POLE,
        "rgb": np.array([[120, 120, 125]], np.uint8),
        "inten": np.float32(16000.0),
    }


def _wires(s: Scene, rng, n: int) -> dict:
    w = s.wires[rng.integers(0, len(s.wires), n)]
    t = rng.random(n)
    p = w[:, :3] + t[:, None] * (w[:, 3:] - w[:, :3])
    return {
        "x": p[:, 0],
        "y": p[:, 1],
        "z": p[:, 2] - 0.7 * 4 * t * (1 - t),
        "cls": WIRE,
        "rgb": np.array([[40, 40, 45]], np.uint8),
        "inten": np.float32(6000.0),
        "nret": np.full(n, 2),
    }


FEATURES = {
    "ground": (_ground, None),
    "building": (_buildings, "s_pick"),
    "crown": (_crowns, "trees"),
    "trunk": (_trunks, "trees"),
    "bush": (_bushes, "bushes"),
    "pole": (_poles_pts, "poles"),
    "wire": (_wires, "wires"),
}


def sample_block(s: Scene, rng, n: int) -> dict:
    """``n`` points of the scene: per-feature counts from a multinomial, then each feature's sampler."""
    names = [k for k, (_, need) in FEATURES.items() if need is None or len(getattr(s, need))]
    p = np.array([CLASS_FRACTIONS[k] for k in names])
    counts = rng.multinomial(n, p / p.sum())
    parts = [FEATURES[k][0](s, rng, int(c)) for k, c in zip(names, counts) if c]
    sizes = [len(q["x"]) for q in parts]
    cat = lambda key, default=None, dim=(): np.concatenate(
        [np.broadcast_to(q.get(key, default), (m,) + dim) for q, m in zip(parts, sizes)]
    )
    out = {"x": cat("x"), "y": cat("y"), "z": cat("z")}
    out["classification"] = np.repeat(np.array([q["cls"] for q in parts], np.uint8), sizes)
    jitter = rng.random(n, np.float32)  # one draw shared by colour, intensity and nir noise
    col = (cat("rgb", dim=(3,)).astype(np.float32) + (jitter[:, None] * np.float32(24) - np.float32(12))) * np.float32(
        257
    )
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
