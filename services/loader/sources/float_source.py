""":class:`FloatSource`, the base of every float-coordinate reader (PLY, XYZ/TXT/CSV, E57).

Why a shared base: the three formats differ only in how they hand over columns; the rules that
make their points buildable are the same and must not drift apart between readers:

* quantize x/y/z to int32 at ``scale`` (default 1 mm) around ``offset = floor(minimum of the first
  block of finite points)``. The file's true minimum would cost a whole extra pass over a text
  file; at 1 mm the grid reaches +-2,147 km around that offset, which any real survey fits, and a
  file that does not is refused with one sentence (use a coarser ``--scale``). The offset is a
  multiple of 1000 grid steps (whole metres at 1 mm), so tiles of one survey read at one scale
  land on one grid (the builder checks).
* drop rows with NaN/inf coordinates and count them (``dropped_nonfinite``), or refuse the file
  at the first one when ``strict``.
* map column names to laspy dimension names with LAS types (colour -> uint16 red/green/blue with
  ``rgb_bits`` 8 for 8-bit values, intensity -> uint16, classification -> uint8, ...); columns
  with other names stay extra attributes with their own type.
"""

from __future__ import annotations

import re
from collections.abc import Iterator

import numpy as np

from .base import Attribute, PointSource, SourceError, SourceInfo, quantize

COORDS = ("X", "Y", "Z")
#: lower-cased input column name -> laspy dimension
ALIASES = {
    "x": "x",
    "y": "y",
    "z": "z",
    "easting": "x",
    "northing": "y",
    "height": "z",
    "elevation": "z",
    "r": "red",
    "red": "red",
    "diffuse_red": "red",
    "g": "green",
    "green": "green",
    "diffuse_green": "green",
    "b": "blue",
    "blue": "blue",
    "diffuse_blue": "blue",
    "i": "intensity",
    "intensity": "intensity",
    "scalar_intensity": "intensity",
    "reflectance": "intensity",
    "c": "classification",
    "class": "classification",
    "classification": "classification",
    "scalar_classification": "classification",
    "label": "classification",
    "return_number": "return_number",
    "number_of_returns": "number_of_returns",
    "user_data": "user_data",
    "point_source_id": "point_source_id",
    "gps_time": "gps_time",
    "time": "gps_time",
    "scalar_gpstime": "gps_time",
}
LAS_TYPES = {
    "red": "u2",
    "green": "u2",
    "blue": "u2",
    "intensity": "u2",
    "classification": "u1",
    "return_number": "u1",
    "number_of_returns": "u1",
    "user_data": "u1",
    "point_source_id": "u2",
    "gps_time": "f8",
}


def las_name(column: str) -> str:
    key = column.strip().lower()
    if key in ALIASES:
        return ALIASES[key]
    name = re.sub(r"[^a-z0-9_]", "_", key).strip("_") or "column"
    return name if not name[0].isdigit() else f"c{name}"


def parse_scale(scale) -> np.ndarray:
    s = np.broadcast_to(np.asarray(0.001 if scale is None else scale, dtype=np.float64), (3,)).copy()
    if not np.all(np.isfinite(s) & (s > 0)):
        raise SourceError(f"--scale must be positive (got {scale}).")
    return s


class FloatSource(PointSource):
    """Subclasses set ``path``, ``_fields`` [(column key, numpy dtype)], ``_xyz`` (three keys) and
    implement ``_blocks(n)`` (dicts key -> array, ``n`` rows at most), then call ``_setup``."""

    path: str
    _fields: list[tuple[str, np.dtype]]
    _xyz: tuple[str, str, str]

    def _blocks(self, n: int) -> Iterator[dict[str, np.ndarray]]:
        raise NotImplementedError

    def _setup(
        self,
        fmt: str,
        point_count: int,
        scale,
        strict: bool,
        crs_wkt: str | None = None,
        native_ranges: dict[str, float] | None = None,
    ) -> None:
        self.strict = bool(strict)
        self._scale = parse_scale(scale)
        first = None
        for block in self._blocks(65536):
            xyz = _coordinates(block, self._xyz)
            fin = np.isfinite(xyz).all(axis=1)
            if fin.any():
                first = (block, xyz[fin])
                break
        if first is None:
            raise SourceError(f"{self.path}: contains no points with finite coordinates.")
        block, xyz = first
        step = np.round(self._scale * 1000.0, 12)  # 1 m at 1 mm: a whole number of grid steps
        self._offset = np.floor(xyz.min(axis=0) / step) * step
        # column -> (laspy name, output dtype, factor): factors come from the column's declared
        # type or, for floats, from the first block (0..1 colours/intensities are rescaled)
        self._map: list[tuple[str, str, np.dtype, float]] = []
        rgb_bits, seen = 16, set()
        for key, dt in self._fields:
            if key in self._xyz:
                continue
            name = las_name(key)
            if name in seen or name in ("x", "y", "z"):
                continue
            seen.add(name)
            dt = np.dtype(dt)
            factor = 1.0
            if name in ("red", "green", "blue", "intensity"):
                top = (native_ranges or {}).get(key)
                if top is None:
                    if dt.kind == "u" and dt.itemsize <= 2:  # uchar / ushort: the type is the range
                        top = float(np.iinfo(dt).max)
                    else:
                        col = np.asarray(block[key], np.float64)
                        peak = float(np.nanmax(col)) if col.size and np.isfinite(col).any() else 1.0
                        top = 1.0 if peak <= 1.0 else (255.0 if peak <= 255.0 else 65535.0)
                if name == "intensity":
                    # integer intensities keep their units; 0..1 floats (and declared ranges) -> 16 bit
                    factor = 1.0 if (key not in (native_ranges or {}) and top > 1.0) else 65535.0 / top
                elif 1.0 < top <= 255.0:
                    rgb_bits, factor = 8, 255.0 / top  # 8-bit colours stay 0..255 (LAS 8-in-16)
                else:
                    factor = 65535.0 / top
            out = np.dtype(LAS_TYPES.get(name, dt if dt.kind in "uif" else "f8"))
            self._map.append((key, name, out, factor))
        self.raw_dtype = np.dtype([(c, "<i4") for c in COORDS] + [(n, o) for _, n, o, _ in self._map])
        self.attributes = tuple(Attribute(n, o) for _, n, o, _ in self._map)
        self.dropped_nonfinite = 0
        self.info = SourceInfo(
            path=self.path,
            format=fmt,
            point_count=point_count,
            scale=tuple(float(v) for v in self._scale),
            offset=tuple(float(v) for v in self._offset),
            crs_wkt=crs_wkt,
            rgb_bits=rgb_bits if "red" in seen else 16,
        )

    def chunks(self, chunk_points: int) -> Iterator[np.ndarray]:
        self.dropped_nonfinite = 0
        row = 0
        for block in self._blocks(chunk_points):
            xyz = _coordinates(block, self._xyz)
            fin = np.isfinite(xyz).all(axis=1)
            bad = len(fin) - int(np.count_nonzero(fin))
            if bad:
                if self.strict:
                    at = row + int(np.argmin(fin)) + 1
                    raise SourceError(f"{self.path}: point {at:,} has a NaN or infinite coordinate (strict mode).")
                self.dropped_nonfinite += bad
                xyz = xyz[fin]
            row += len(fin)
            out = np.empty(len(xyz), self.raw_dtype)
            q = quantize(xyz, self._scale, self._offset, self.path)
            for a, c in enumerate(COORDS):
                out[c] = q[:, a]
            for key, name, dt, factor in self._map:
                col = np.asarray(block[key])
                if bad:
                    col = col[fin]
                out[name] = _convert(col, dt, factor)
            if len(out):
                yield out

    def decode(self, raw: np.ndarray) -> dict[str, np.ndarray]:
        return {a.name: np.ascontiguousarray(raw[a.name]) for a in self.attributes}


def _coordinates(block: dict[str, np.ndarray], keys) -> np.ndarray:
    """(n, 3) float64 coordinates of a block; values that do not convert (NaN, overflow) become
    non-finite and are dropped or refused by the caller, without numpy's warning on stderr."""
    with np.errstate(invalid="ignore", over="ignore"):
        return np.stack([np.asarray(block[k], np.float64) for k in keys], axis=1)


def _convert(col: np.ndarray, dt: np.dtype, factor: float) -> np.ndarray:
    if factor == 1.0 and (dt.kind == "f" or (col.dtype.kind in "ui" and np.can_cast(col.dtype, dt))):
        return col.astype(dt, copy=False)
    v = col.astype(np.float64) * factor
    if dt.kind in "ui":
        info = np.iinfo(dt)
        v = np.clip(np.rint(np.nan_to_num(v)), info.min, info.max)
    return v.astype(dt)
