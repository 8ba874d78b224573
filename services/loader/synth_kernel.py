"""The compiled point sampler of a `pcvr synth` town: point ``i`` is a pure function of (seed, i).

Why counter-based and compiled: a billion-point scene is streamed into `pcvr build` twice (a
sample of runs spread over the cloud, then every point), so any range of points must cost only
its own points, whatever came before it, and generating must stay far cheaper than building
(numpy's per-feature passes made ~1.4 M points/s, slower than the build itself). Every random
number is a hash of (seed, point index, draw number) -- splitmix64's finaliser -- so a range is
generated directly, in any chunking, on any thread (``nogil``), bit for bit the same.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_OPTS = dict(nogil=True, cache=True, boundscheck=False)

_G = np.uint64(0x9E3779B97F4A7C15)  # golden-ratio increment: draw k of a point
_H = np.uint64(0xD1B54A32D192ED03)  # point index increment
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_INV53 = 1.0 / 9007199254740992.0
_TAU = 2.0 * math.pi

# feature numbers: the order of services.loader.synth_layout.CLASS_FRACTIONS
GROUND_F, BUILDING_F, CROWN_F, TRUNK_F, BUSH_F, POLE_F, WIRE_F = range(7)
GROUND, LOW_VEG, MED_VEG, HIGH_VEG, BUILDING, WIRE, POLE = 2, 3, 4, 5, 6, 14, 15
GROUND_TRIES = 64  # draws of a ground position before one under a roof is kept anyway


def seed_key(seed: int) -> np.uint64:
    """The 64-bit stream key of a seed (any Python int, negative ones included)."""
    z = (int(seed) * 0x9E3779B97F4A7C15 + 0x5CE7E) & 0xFFFFFFFFFFFFFFFF
    for shift, mult in ((30, 0xBF58476D1CE4E5B9), (27, 0x94D049BB133111EB)):
        z = ((z ^ (z >> shift)) * mult) & 0xFFFFFFFFFFFFFFFF
    return np.uint64(z ^ (z >> 31))


@njit(inline="always")
def _mix(z):
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@njit(inline="always")
def _unit(key, k):
    """Draw ``k`` of the point whose key is ``key``: uniform in [0, 1)."""
    return float(_mix(key + np.uint64(k) * _G) >> _S11) * _INV53


@njit(inline="always")
def _normal(key, k):
    """About N(0, 1): the sum of four uniforms, centred and scaled (Irwin-Hall; scanner noise
    needs its spread, not its tails, and this costs a tenth of Box-Muller's log and cos)."""
    return (_unit(key, k) + _unit(key, k + 1) + _unit(key, k + 2) + _unit(key, k + 3) - 2.0) * 1.7320508075688772


@njit(inline="always")
def _sin(x):
    """sin to ~1e-6 for any x: reduced to [-pi/2, pi/2], then a degree-9 polynomial (libm's sin
    was the generator's largest cost; terrain and circles need millimetres at most)."""
    x = x - _TAU * math.floor(x / _TAU + 0.5)  # [-pi, pi]
    a = min(abs(x), math.pi - abs(x))  # folded into [-pi/2, pi/2] without a branch to mispredict
    x = a if x >= 0 else -a
    x2 = x * x
    return x * (1.0 + x2 * (-1.0 / 6 + x2 * (1.0 / 120 + x2 * (-1.0 / 5040 + x2 * (1.0 / 362880)))))


@njit(inline="always")
def _cos(x):
    return _sin(x + 0.5 * math.pi)


@njit(inline="always")
def _pick(key, k, n):
    return min(int(_unit(key, k) * n), n - 1)


@njit(inline="always")
def _row(key, k, n, ranges, f, cell, scan_order):
    """A row of feature ``f``'s table of ``n``: one of the point's cell's rows in scan order, any
    row at random otherwise (both with the table's weights)."""
    if scan_order:
        lo = ranges[f, cell, 0]
        return lo + _pick(key, k, ranges[f, cell, 1] - lo)
    return _pick(key, k, n)


@njit(inline="always")
def _cell_at(cell_cum, place):
    """The first cell whose cumulative share of the points exceeds ``place`` (binary search)."""
    lo, hi = 0, len(cell_cum) - 1
    while lo < hi:
        mid = (lo + hi) >> 1
        if cell_cum[mid] > place:
            hi = mid
        else:
            lo = mid + 1
    return lo


@njit(inline="always")
def _even_bits(v):
    """Bits 0, 2, 4, ... of ``v`` packed together (one axis of a Z-order cell number)."""
    v &= 0x5555555555555555
    v = (v | (v >> 1)) & 0x3333333333333333
    v = (v | (v >> 2)) & 0x0F0F0F0F0F0F0F0F
    v = (v | (v >> 4)) & 0x00FF00FF00FF00FF
    v = (v | (v >> 8)) & 0x0000FFFF0000FFFF
    return (v | (v >> 16)) & 0x00000000FFFFFFFF


@njit(inline="always")
def _height(terrain, x, y):
    """Terrain height (m above the origin): a few long-wavelength sinusoids (no seams anywhere)."""
    z = 0.0
    for t in range(terrain.shape[1]):
        z += terrain[0, t] * _sin(terrain[1, t] * x + terrain[2, t] * y + terrain[3, t])
    return z


@njit(**_OPTS)
def sample_points(
    start,
    indices,
    n_total,
    scan_order,
    levels,
    key0,
    cum,
    cell_cum,
    class_cum,
    ranges,
    side,
    block_m,
    street,
    lot_m,
    nlots,
    terrain,
    rect,
    s_pick,
    s_table,
    s_rgb,
    s_inten,
    tree_pick,
    trees,
    tree_rgb,
    bushes,
    poles,
    wires,
    shift,
    inv_scale,
    layout,
    out,
):
    """Points ``start .. start + len(out)`` as packed LAS records into ``out`` ((n, record size)
    uint8, zeroed; GPS time is left to the caller).

    ``indices``: the points' numbers, when not ``start ..`` (an empty array): the runs of a sample
    in one call.

    ``scan_order``: point ``i`` lies in the cell of the Z-order curve (``levels`` levels) where the
    cumulative share ``cell_cum`` of the points passes ``(i + 0.5) / n_total``, with that cell's
    class shares (``class_cum``) and rows (``ranges``), as a survey records a town strip by strip;
    otherwise anywhere in the town, by the town's class shares ``cum``.

    ``layout``: the byte offsets of X, Y, Z, intensity, bit fields, classification, scan angle,
    point source id, red, green, blue, nir (-1: not in the point format), then the shift of the
    number of returns in the bit fields (3, or 4 from format 6) and the scan angle's encoding
    (0: int8 degrees, 1: int16 in 0.006 degree steps). Packing here, not with numpy's field
    assignments, halves the cost of a record.
    """
    n = out.shape[0]
    n_lots = rect.shape[1]
    cell_m = side / (1 << levels)
    listed = len(indices) > 0
    c0 = 0
    for j in range(n):
        i = indices[j] if listed else start + j
        key = _mix(np.uint64(i) * _H + key0)
        if scan_order:
            place = (i + 0.5) / n_total
            if not (cell_cum[c0] > place and (c0 == 0 or cell_cum[c0 - 1] <= place)):
                c0 = _cell_at(cell_cum, place)  # left the last point's cell (a run holds thousands)
        shares = class_cum[c0] if scan_order else cum
        cx, cy = float(_even_bits(c0)) * cell_m, float(_even_bits(c0 >> 1)) * cell_m
        u = _unit(key, 0)
        f = 0
        while f < 6 and u >= shares[f]:
            f += 1
        jitter = _unit(key, 1)
        nr = 1
        if f == GROUND_F:
            x = y = 0.0
            on_street = False
            for attempt in range(GROUND_TRIES):  # reject points under roofs (nobody measures those)
                if scan_order:
                    x, y = cx + _unit(key, 30 + 2 * attempt) * cell_m, cy + _unit(key, 31 + 2 * attempt) * cell_m
                else:
                    x, y = _unit(key, 30 + 2 * attempt) * side, _unit(key, 31 + 2 * attempt) * side
                bx, by = math.floor(x / block_m), math.floor(y / block_m)
                fx, fy = x - bx * block_m, y - by * block_m
                lot = int((bx * 2 + (fx >= street + lot_m)) * nlots + (by * 2 + (fy >= street + lot_m)))
                lot = min(lot, n_lots - 1)
                on_street = fx < street or fy < street
                if not (rect[0, lot] <= x < rect[2, lot] and rect[1, lot] <= y < rect[3, lot]):
                    break
            z = _height(terrain, x, y) + _normal(key, 2) * 0.03
            c = GROUND
            if on_street:
                r, g, b, inten = 95.0, 95.0, 100.0, 9000.0
            else:
                r, g, b, inten = 85.0, 125.0, 60.0, 21000.0
        elif f == BUILDING_F:
            k = s_pick[_row(key, 2, len(s_pick), ranges, f, c0, scan_order)]
            a, bb = _unit(key, 3), _unit(key, 4)
            if s_table[k, 9] > 0 and a + bb > 1:  # triangles: fold the far half of the square back
                a, bb = 1 - a, 1 - bb
            x = s_table[k, 0] + a * s_table[k, 3] + bb * s_table[k, 6]
            y = s_table[k, 1] + a * s_table[k, 4] + bb * s_table[k, 7]
            z = s_table[k, 2] + a * s_table[k, 5] + bb * s_table[k, 8] + _normal(key, 5) * 0.02
            c = BUILDING
            r, g, b, inten = float(s_rgb[k, 0]), float(s_rgb[k, 1]), float(s_rgb[k, 2]), float(s_inten[k])
        elif f == CROWN_F or f == BUSH_F:
            dz = 2.0 * _unit(key, 3) - 1.0  # a direction uniform on the sphere
            phi = _TAU * _unit(key, 4)
            rho = math.sqrt(max(1.0 - dz * dz, 0.0))
            dx, dy = rho * _cos(phi), rho * _sin(phi)
            if f == CROWN_F:
                k = tree_pick[_row(key, 2, len(tree_pick), ranges, f, c0, scan_order)]
                rad = trees[k, 4] * (0.55 + 0.45 * math.sqrt(_unit(key, 5)))  # leaves throughout, denser outside
                x, y = trees[k, 0] + dx * rad, trees[k, 1] + dy * rad
                z = trees[k, 2] + trees[k, 3] + trees[k, 4] * 1.1 + dz * rad * 1.2
                c = HIGH_VEG
                r, g, b = float(tree_rgb[k, 0]), float(tree_rgb[k, 1]), float(tree_rgb[k, 2])
                inten = 30000.0 * (0.9 + 0.2 * _unit(key, 6))
                nr = 1 + _pick(key, 7, 4)
            else:
                k = _row(key, 2, len(bushes), ranges, f, c0, scan_order)
                rad = bushes[k, 3]
                x, y, z = bushes[k, 0] + dx * rad, bushes[k, 1] + dy * rad, bushes[k, 2] + abs(dz) * rad
                c = LOW_VEG
                r, g, b, inten = 70.0, 120.0, 45.0, 25000.0
                nr = 1 + _pick(key, 7, 2)
        elif f == TRUNK_F:
            k = _row(key, 2, len(trees), ranges, f, c0, scan_order)
            a = _TAU * _unit(key, 3)
            x, y = trees[k, 0] + 0.2 * _cos(a), trees[k, 1] + 0.2 * _sin(a)
            z = trees[k, 2] + _unit(key, 4) * (trees[k, 3] + trees[k, 4] * 0.5)
            c = MED_VEG
            r, g, b, inten = 95.0, 70.0, 45.0, 18000.0
        elif f == POLE_F:
            k = _row(key, 2, len(poles), ranges, f, c0, scan_order)
            a = _TAU * _unit(key, 3)
            x, y = poles[k, 0] + 0.13 * _cos(a), poles[k, 1] + 0.13 * _sin(a)
            z = poles[k, 2] + _unit(key, 4) * poles[k, 3]
            c = POLE
            r, g, b, inten = 120.0, 120.0, 125.0, 16000.0
        else:
            k = _row(key, 2, len(wires), ranges, f, c0, scan_order)
            t = _unit(key, 3)
            x = wires[k, 0] + t * (wires[k, 3] - wires[k, 0])
            y = wires[k, 1] + t * (wires[k, 4] - wires[k, 1])
            z = wires[k, 2] + t * (wires[k, 5] - wires[k, 2]) - 0.7 * 4 * t * (1 - t)  # sag
            c = WIRE
            r, g, b, inten = 40.0, 40.0, 45.0, 6000.0
            nr = 2
        for axis, v in enumerate((x, y, z)):
            _put(out, j, layout[axis], int(np.rint((v + shift[axis]) * inv_scale)), 4)
        noise = jitter * 24.0 - 12.0  # one draw shared by colour and intensity noise
        _put(out, j, layout[3], int(min(max(inten * (0.85 + 0.3 * jitter), 0.0), 65535.0)), 2)
        ret = min(1 + _pick(key, 20, 4), nr)
        out[j, layout[4]] = ret | (nr << layout[12])
        out[j, layout[5]] = c
        strip = math.floor(x / 250.0)
        scan = min(max((x - strip * 250.0 - 125.0) * (20.0 / 125.0), -90.0), 90.0)
        if layout[13] == 0:
            out[j, layout[6]] = int(scan) & 0xFF
        else:
            _put(out, j, layout[6], int(np.rint(scan * (1 / 0.006))), 2)
        _put(out, j, layout[7], strip + 1, 2)
        if layout[8] >= 0:
            _put(out, j, layout[8], int(min(max((r + noise) * 257.0, 0.0), 65535.0)), 2)
            _put(out, j, layout[9], int(min(max((g + noise) * 257.0, 0.0), 65535.0)), 2)
            _put(out, j, layout[10], int(min(max((b + noise) * 257.0, 0.0), 65535.0)), 2)
        if layout[11] >= 0:
            _put(out, j, layout[11], 48000 if LOW_VEG <= c <= HIGH_VEG else 15000, 2)


@njit(inline="always")
def _put(out, j, offset, value, size):
    """``size`` little-endian bytes of the integer ``value`` (two's complement) at ``offset``."""
    for i in range(size):
        out[j, offset + i] = (value >> (8 * i)) & 0xFF
