"""What the kd-tree builder needs from an input file, whatever its format.

A source streams *raw records*: a numpy structured array per chunk whose fields include int32
``X``, ``Y``, ``Z`` (coordinates already quantized: world = int * scale + offset, float64). The
builder spills raw records to disk untouched and calls :meth:`PointSource.decode` only when a
subtree is built, so decoding bit fields runs in parallel and only once. For LAS the raw record is
the file's own point record (exact, extra bytes included); float formats (PLY, CSV, E57) quantize
in the reader and drop non-finite rows (counted in ``dropped_nonfinite``, or refused when strict).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from services.runtime.errors import UserError

Vec3 = tuple[float, float, float]


class SourceError(UserError):
    """An input file that cannot be read as what it claims to be (one sentence naming the file)."""


@dataclass(frozen=True)
class SourceInfo:
    path: str
    format: str  # e.g. "LAS 1.2 point format 3", "PLY binary_little_endian"
    point_count: int  # declared count (-1 when the format does not say)
    scale: Vec3
    offset: Vec3
    bounds_min: Vec3 | None = None  # declared bounds, when the format has them
    bounds_max: Vec3 | None = None
    crs_wkt: str | None = None
    crs_geotiff_keys: tuple[int, ...] | None = None
    las_point_format: int | None = None
    las_version: str | None = None
    rgb_bits: int = 16  # 8 when colours are 8-bit values (PLY uchar, LAS 8-in-16)
    extra: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Attribute:
    name: str  # laspy dimension name ("intensity", "red", ...)
    dtype: np.dtype


class PointSource:
    """Base class: subclasses set ``info``, ``raw_dtype``, ``attributes`` and implement the two readers."""

    info: SourceInfo
    raw_dtype: np.dtype  # structured; has int32 fields X, Y, Z
    attributes: tuple[Attribute, ...]  # what decode() returns, in order
    dropped_nonfinite: int = 0  # rows dropped so far for NaN/inf coordinates

    def chunks(self, chunk_points: int) -> Iterator[np.ndarray]:
        """Raw records in file order, ``chunk_points`` at a time (the last chunk may be shorter)."""
        raise NotImplementedError

    def decode(self, raw: np.ndarray) -> dict[str, np.ndarray]:
        """Attribute columns (contiguous arrays, one per :attr:`attributes` entry) of raw records."""
        raise NotImplementedError

    def narrow(self, names: tuple[str, ...] | None) -> None:
        """Keep only the attributes named (``--attributes``); unknown names are a user error."""
        if names is None:
            return
        have = {a.name for a in self.attributes}
        unknown = [n for n in names if n not in have]
        if unknown:
            raise SourceError(
                f"{self.info.path}: has no attribute {unknown[0]!r} (it has {', '.join(sorted(have)) or 'none'})."
            )
        self.attributes = tuple(a for a in self.attributes if a.name in names)

    def close(self) -> None:
        pass


def require_file(path: str | Path) -> Path:
    p = Path(path)
    if not p.exists():
        raise SourceError(f"{p}: no such file.")
    if not p.is_file():
        raise SourceError(f"{p}: not a regular file.")
    try:
        with open(p, "rb") as fh:
            fh.read(1)
    except OSError as exc:
        raise SourceError(f"{p}: cannot be read ({exc.strerror}).") from None
    return p


def quantize(xyz: np.ndarray, scale: np.ndarray, offset: np.ndarray, path: str) -> np.ndarray:
    """float64 (n, 3) -> int32 (n, 3); refuses coordinates the int32 grid cannot hold (those that
    overflow to infinity included, without numpy's warning on stderr)."""
    with np.errstate(over="ignore", invalid="ignore"):
        q = np.rint((xyz - offset) / scale)
    if q.size and (q.min() < -(2**31) or q.max() > 2**31 - 1):
        raise SourceError(
            f"{path}: coordinates span more than the 32-bit grid allows at scale "
            f"({', '.join(f'{float(v):g}' for v in np.ravel(scale))}); "
            f"use a coarser --scale."
        )
    return q.astype(np.int32)
