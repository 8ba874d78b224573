"""PLY inputs (ascii, binary little/big endian) and :class:`FloatSource`, the base of every
float-coordinate reader (PLY, XYZ/TXT/CSV, E57).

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

import io
import os
import re
import warnings
from typing import Iterator

import numpy as np
import pyarrow as pa
import pyarrow.csv as pcsv

from .base import Attribute, PointSource, SourceError, SourceInfo, quantize, require_file

COORDS = ("X", "Y", "Z")
#: lower-cased input column name -> laspy dimension
ALIASES = {
    "x": "x", "y": "y", "z": "z", "easting": "x", "northing": "y", "height": "z", "elevation": "z",
    "r": "red", "red": "red", "diffuse_red": "red", "g": "green", "green": "green", "diffuse_green": "green",
    "b": "blue", "blue": "blue", "diffuse_blue": "blue",
    "i": "intensity", "intensity": "intensity", "scalar_intensity": "intensity", "reflectance": "intensity",
    "c": "classification", "class": "classification", "classification": "classification",
    "scalar_classification": "classification", "label": "classification",
    "return_number": "return_number", "number_of_returns": "number_of_returns", "user_data": "user_data",
    "point_source_id": "point_source_id", "gps_time": "gps_time", "time": "gps_time", "scalar_gpstime": "gps_time",
}
LAS_TYPES = {"red": "u2", "green": "u2", "blue": "u2", "intensity": "u2", "classification": "u1",
             "return_number": "u1", "number_of_returns": "u1", "user_data": "u1", "point_source_id": "u2",
             "gps_time": "f8"}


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

    def _setup(self, fmt: str, point_count: int, scale, strict: bool, crs_wkt: str | None = None,
               native_ranges: dict[str, float] | None = None) -> None:
        self.strict = bool(strict)
        self._scale = parse_scale(scale)
        first = None
        for block in self._blocks(65536):
            xyz = np.stack([np.asarray(block[k], np.float64) for k in self._xyz], axis=1)
            fin = np.isfinite(xyz).all(axis=1)
            if fin.any():
                first = (block, xyz[fin])
                break
        if first is None:
            raise SourceError(f"{self.path}: contains no points with finite coordinates.")
        block, xyz = first
        step = np.round(self._scale * 1000.0, 12)      # 1 m at 1 mm: a whole number of grid steps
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
                    if dt.kind == "u" and dt.itemsize <= 2:     # uchar / ushort: the type is the range
                        top = float(np.iinfo(dt).max)
                    else:
                        col = np.asarray(block[key], np.float64)
                        peak = float(np.nanmax(col)) if col.size and np.isfinite(col).any() else 1.0
                        top = 1.0 if peak <= 1.0 else (255.0 if peak <= 255.0 else 65535.0)
                if name == "intensity":
                    # integer intensities keep their units; 0..1 floats (and declared ranges) -> 16 bit
                    factor = 1.0 if (key not in (native_ranges or {}) and top > 1.0) else 65535.0 / top
                elif 1.0 < top <= 255.0:
                    rgb_bits, factor = 8, 255.0 / top     # 8-bit colours stay 0..255 (LAS 8-in-16)
                else:
                    factor = 65535.0 / top
            out = np.dtype(LAS_TYPES.get(name, dt if dt.kind in "uif" else "f8"))
            self._map.append((key, name, out, factor))
        self.raw_dtype = np.dtype([(c, "<i4") for c in COORDS] + [(n, o) for _, n, o, _ in self._map])
        self.attributes = tuple(Attribute(n, o) for _, n, o, _ in self._map)
        self.dropped_nonfinite = 0
        self.info = SourceInfo(path=self.path, format=fmt, point_count=point_count,
                               scale=tuple(float(v) for v in self._scale),
                               offset=tuple(float(v) for v in self._offset), crs_wkt=crs_wkt,
                               rgb_bits=rgb_bits if "red" in seen else 16)

    def chunks(self, chunk_points: int) -> Iterator[np.ndarray]:
        self.dropped_nonfinite = 0
        row = 0
        for block in self._blocks(chunk_points):
            xyz = np.stack([np.asarray(block[k], np.float64) for k in self._xyz], axis=1)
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


def _convert(col: np.ndarray, dt: np.dtype, factor: float) -> np.ndarray:
    if factor == 1.0 and (dt.kind == "f" or col.dtype.kind in "ui" and np.can_cast(col.dtype, dt)):
        return col.astype(dt, copy=False)
    v = col.astype(np.float64) * factor
    if dt.kind in "ui":
        info = np.iinfo(dt)
        v = np.clip(np.rint(np.nan_to_num(v)), info.min, info.max)
    return v.astype(dt)


# --------------------------------------------------------------------------- PLY
class PlySource(FloatSource):
    """The ``vertex`` element of a PLY file. Binary data is memory-mapped (plyfile parses the
    header), ascii lines are parsed a chunk at a time, so neither sits in memory whole."""

    def __init__(self, path: str, scale=None, strict: bool = False, **_ignored):
        from plyfile import PlyData, PlyParseError

        p = require_file(path)
        self.path = str(p)
        with open(p, "rb") as fh:
            if fh.read(4)[:3] != b"ply":
                raise SourceError(f"{self.path}: not a PLY file (it does not start with 'ply').")
            fh.seek(0)
            try:
                ply = PlyData._parse_header(fh)
            except (PlyParseError, UnicodeDecodeError, ValueError) as exc:
                raise SourceError(f"{self.path}: unreadable PLY header ({_first_line(exc)}).") from None
            data_start = fh.tell()
        self._ascii = bool(ply.text)
        self._order = ply.byte_order
        names = [e.name for e in ply.elements]
        if "vertex" not in names:
            raise SourceError(f"{self.path}: has no 'vertex' element (it has {', '.join(names) or 'none'}).")
        vi = names.index("vertex")
        vertex = ply.elements[vi]
        props = [q.name for q in vertex.properties]
        if any(hasattr(q, "len_dtype") for q in vertex.properties):
            raise SourceError(f"{self.path}: its vertex element has a list property, which pcvr cannot read as points.")
        lower = {n.lower(): n for n in props}
        missing = [c for c in "xyz" if c not in lower]
        if missing:
            raise SourceError(f"{self.path}: its vertex element has no {missing[0]!r} property.")
        self._xyz = tuple(lower[c] for c in "xyz")
        self._count = int(vertex.count)
        if self._count == 0:
            raise SourceError(f"{self.path}: the PLY header declares zero vertices.")
        self._dtype = vertex.dtype(self._order)
        self._fields = [(n, self._dtype[n].newbyteorder("=")) for n in props]
        self._props = props
        before = ply.elements[:vi]
        self._header_lines = 0
        if self._ascii:
            with open(p, "rb") as fh:
                self._header_lines = fh.read(data_start).count(b"\n")
            self._skip_lines = sum(int(e.count) for e in before)
            self._data_start = data_start
        else:
            if any(any(hasattr(q, "len_dtype") for q in e.properties) for e in before):
                raise SourceError(f"{self.path}: elements with list properties come before 'vertex'; "
                                  f"pcvr reads binary PLY files whose vertices come first.")
            self._data_start = data_start + sum(int(e.count) * e.dtype(self._order).itemsize for e in before)
            need = self._data_start + self._count * self._dtype.itemsize
            have = os.path.getsize(p)
            if have < need:
                raise SourceError(f"{self.path}: truncated: the header declares {self._count:,} vertices "
                                  f"({need:,} bytes) but the file has {have:,} bytes.")
        kind = "ascii" if self._ascii else {"<": "binary_little_endian", ">": "binary_big_endian"}.get(
            self._order, "binary")
        self._setup(f"PLY {kind}", self._count, scale, strict)

    def _blocks(self, n: int) -> Iterator[dict[str, np.ndarray]]:
        if not self._ascii:
            mm = np.memmap(self.path, dtype=self._dtype, mode="r", offset=self._data_start, shape=(self._count,))
            for lo in range(0, self._count, n):
                part = mm[lo:lo + n]
                yield {k: np.asarray(part[k]).astype(self._dtype[k].newbyteorder("="), copy=True)
                       for k in self._props}
            del mm
            return
        nprop = len(self._props)
        with open(self.path, "rb") as fh:
            fh.seek(self._data_start)
            skip_lines(fh, self._skip_lines)
            line = self._header_lines + self._skip_lines + 1
            done = 0
            for block, lines in line_blocks(fh, n, self._count, line_len=16 * nprop):
                values = parse_block(block, lines, nprop, self.path, line)
                if len(values) < lines:        # blank lines are not vertices
                    raise SourceError(f"{self.path}: line {line:,} and the following lines hold blank lines "
                                      f"among the vertices.")
                yield {k: values[:, i] for i, k in enumerate(self._props)}
                done += lines
                line += lines
            if done < self._count:
                raise SourceError(f"{self.path}: truncated: the header declares {self._count:,} vertices "
                                  f"but the file ends after {done:,}.")


def skip_lines(fh, count: int) -> None:
    """Move ``fh`` past ``count`` lines (and not a byte further: the caller reads on from there)."""
    pos = fh.tell()
    while count > 0:
        data = fh.read(1 << 20)
        if not data:
            return
        nl = np.flatnonzero(np.frombuffer(data, np.uint8) == 10)
        if len(nl) >= count:
            fh.seek(pos + int(nl[count - 1]) + 1)
            return
        count -= len(nl)
        pos += len(data)


def line_blocks(fh, n: int, limit: int | None = None, line_len: int = 64) -> Iterator[tuple[bytes, int]]:
    """Blocks of at most ``n`` whole lines (``limit`` lines in all) as (bytes, line count), with
    no Python step per line: newlines are counted and located by bytes.count and numpy."""
    buf, done, eof = b"", 0, False
    while limit is None or done < limit:
        want = n if limit is None else min(n, limit - done)
        nl = buf.count(b"\n")
        while nl < want and not eof:
            more = fh.read(max(1 << 16, int((want - nl) * line_len * 1.2)))
            eof = not more
            buf += more
            nl += more.count(b"\n")
        if nl >= want:
            cut = int(np.flatnonzero(np.frombuffer(buf, np.uint8) == 10)[want - 1]) + 1
            block, buf, lines = buf[:cut], buf[cut:], want
        else:
            block, buf = buf, b""
            lines = nl + (1 if block and not block.endswith(b"\n") else 0)
            if lines == 0:
                return
        done += lines
        yield block, lines


def parse_block(data: bytes, nlines: int, ncols: int, path: str, first_line: int, arrow: bool = True) -> np.ndarray:
    """Whitespace-separated numeric lines -> float64 (n, ncols); names the first bad line.

    Fast paths first: pyarrow's parser (single spaces, as PLY writers emit), then numpy's C text
    parser (any whitespace); a block either rejects goes through the slow path that finds the
    line to name (or skips blank lines).
    """
    if arrow:
        names = [f"c{i}" for i in range(ncols)]
        try:
            t = pcsv.read_csv(io.BytesIO(data), read_options=pcsv.ReadOptions(column_names=names),
                              parse_options=pcsv.ParseOptions(delimiter=" "),
                              convert_options=pcsv.ConvertOptions(column_types={c: pa.float64() for c in names},
                                                                  null_values=[], strings_can_be_null=False))
            if t.num_rows == nlines:
                return np.stack([t.column(c).to_numpy() for c in names], axis=1)
        except pa.ArrowInvalid:
            pass
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            values = np.fromstring(data, dtype=np.float64, sep=" ")
        except (ValueError, DeprecationWarning):
            values = None
    if values is not None and values.size == nlines * ncols:
        return values.reshape(nlines, ncols)
    rows = []
    for i, ln in enumerate(data.split(b"\n")):
        tokens = ln.split()
        if not tokens:
            continue
        for t in tokens:
            try:
                float(t)
            except ValueError:
                raise SourceError(f"{path}: line {first_line + i:,} has a non-numeric value "
                                  f"{t.decode('latin-1')!r}.") from None
        if len(tokens) != ncols:
            raise SourceError(f"{path}: line {first_line + i:,} has {len(tokens)} value{'s' if len(tokens) != 1 else ''}, "
                              f"expected {ncols}.")
        rows.append(tokens)
    return np.array(rows, dtype=np.bytes_).astype(np.float64).reshape(len(rows), ncols)


def _first_line(exc: Exception) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


__all__ = ["FloatSource", "PlySource", "las_name", "line_blocks", "parse_block", "skip_lines", "parse_scale"]
