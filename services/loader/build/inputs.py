"""Several input files (tiles) as one cloud: agreement checks, one integer grid, two passes.

Tiles must share the CRS, the scale and the record layout; their offsets may differ by whole
grid steps, which are added to X/Y/Z so every point lands on the first tile's grid exactly.
Pass 1 keeps a decimated sample (for the top splits) and, for inputs that are costly to read
twice (LAZ, text, PLY, E57), spills raw records in input order so pass 2 reads plain bytes.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

from services.loader.sources import PointSource, open_source
from services.loader.synth_source import is_synth, open_synth
from services.runtime.errors import UserError

SAMPLE_TARGET = 500_000
#: records per run of the sample taken by seeking. A survey's file holds each patch of ground
#: together (strips, tiles), so a run samples one patch: runs of a few records, tens of thousands
#: of them, reach every patch of a billion-point town (4,096 cells of ~110 m) where runs of 512
#: (976 runs) left three patches in four unsampled and their buckets' bounds to guesswork
SAMPLE_RUN = 8


class Inputs:
    def __init__(self, sources: list[PointSource]):
        self.sources = sources
        first = sources[0]
        self.raw_dtype = first.raw_dtype
        self.attributes = first.attributes
        self.decode = first.decode
        self.scale = np.asarray(first.info.scale, np.float64)
        self.offset = np.asarray(first.info.offset, np.float64)
        self.shifts = []
        for s in sources:
            _check_agrees(first, s)
            d = (np.asarray(s.info.offset) - self.offset) / self.scale
            if np.any(np.abs(d - np.rint(d)) > 1e-6):
                raise UserError(
                    f"{s.info.path}: its offset {_fmt(s.info.offset)} is not a whole number of grid steps "
                    f"{_fmt(self.scale)} from {first.info.path}'s, so the tiles cannot share one grid."
                )
            self.shifts.append(np.rint(d).astype(np.int64))
        self.point_count = -1
        self._spilled: Path | None = None

    # -- description -------------------------------------------------------------------------
    @property
    def paths(self) -> list[str]:
        return [s.info.path for s in self.sources]

    def describe(self) -> str:
        return self.paths[0] if len(self.paths) == 1 else f"{self.paths[0]} and {len(self.paths) - 1} more"

    @property
    def attribute_names(self) -> tuple[str, ...]:
        return tuple(a.name for a in self.attributes)

    @property
    def point_count_estimate(self) -> int:
        counts = [s.info.point_count for s in self.sources]
        return -1 if any(c < 0 for c in counts) else int(sum(counts))

    @property
    def dropped_nonfinite(self) -> int:
        return int(sum(s.dropped_nonfinite for s in self.sources))

    format = property(lambda self: self.sources[0].info.format)
    crs_wkt = property(lambda self: self.sources[0].info.crs_wkt)
    crs_geotiff_keys = property(lambda self: self.sources[0].info.crs_geotiff_keys)
    las_point_format = property(lambda self: self.sources[0].info.las_point_format)
    las_version = property(lambda self: self.sources[0].info.las_version)
    crs_vlrs = property(lambda self: self.sources[0].info.extra.get("crs_vlrs", []))
    extra_bytes = property(
        lambda self: [e for e in self.sources[0].info.extra.get("extra_bytes", []) if e["name"] in self.attribute_names]
    )

    # -- reading -----------------------------------------------------------------------------
    def _source_chunks(self, chunk_points: int) -> Iterator[np.ndarray]:
        for s, shift in zip(self.sources, self.shifts):
            for chunk in s.chunks(chunk_points):
                if len(chunk) == 0:
                    continue
                if shift.any():
                    chunk = chunk.copy()
                    for a, c in enumerate(("X", "Y", "Z")):
                        moved = chunk[c].astype(np.int64) + shift[a]
                        if moved.min() < -(2**31) or moved.max() > 2**31 - 1:
                            raise UserError(
                                f"{s.info.path}: its points do not fit the shared 32-bit grid of the tiles."
                            )
                        chunk[c] = moved
                yield chunk

    def read_all(self, progress) -> np.ndarray:
        parts = []
        for chunk in self._source_chunks(1 << 18):
            parts.append(np.array(chunk, copy=True))
            progress.advance(len(chunk))
        raw = np.concatenate(parts) if parts else np.empty(0, self.raw_dtype)
        self.point_count = len(raw)
        return raw

    def _rereadable(self) -> bool:
        return all(s.info.format.startswith("LAS ") for s in self.sources)

    def sample(self, progress, spill_dir: Path) -> np.ndarray:
        """Pass 1: count points and keep an evenly decimated (s, 3) int32 sample of X, Y, Z."""
        progress.phase("sampling", max(self.point_count_estimate, 1))
        if all(getattr(s, "uncompressed", False) for s in self.sources):
            return self._sample_by_seeking(progress)
        spill = None if self._rereadable() else open(spill_dir / "input.raw", "wb", buffering=1 << 20)
        stride, phase, kept, n = 1, 0, [], 0
        size = 0
        try:
            for chunk in self._source_chunks(1 << 18):
                if spill is not None:
                    spill.write(chunk.tobytes())
                take = chunk[(phase % stride) :: stride] if stride > 1 else chunk
                phase = (phase - len(chunk)) % stride
                xyz = np.stack([take["X"], take["Y"], take["Z"]], axis=1).astype(np.int32)
                kept.append(xyz)
                size += len(xyz)
                if size > 2 * SAMPLE_TARGET:
                    merged = np.concatenate(kept)[::2]
                    kept, size, stride = [merged], len(merged), stride * 2
                n += len(chunk)
                progress.advance(len(chunk))
        finally:
            if spill is not None:
                spill.close()
                self._spilled = spill_dir / "input.raw"
        self.point_count = n
        return np.concatenate(kept) if kept else np.empty((0, 3), np.int32)

    def _sample_by_seeking(self, progress, block: int = SAMPLE_RUN) -> np.ndarray:
        """Uncompressed LAS: the header's count is checked against the file size at open and again
        when pass 2 reads every record, so the sample can come from seeks instead of a full read."""
        total = self.point_count_estimate
        parts = []
        for s, shift in zip(self.sources, self.shifts):
            blocks = max(int(SAMPLE_TARGET * s.info.point_count / max(total, 1)) // block, 1)
            raw = s.sample_blocks(blocks, block)
            parts.append(np.stack([raw["X"], raw["Y"], raw["Z"]], axis=1).astype(np.int64) + shift)
        progress.advance(total)
        self.point_count = total
        return np.concatenate(parts).astype(np.int32)

    def record_ranges(self) -> list[tuple[str, int, int, tuple[int, int, int], str]]:
        """Pass 2's input as (file, byte offset of the first record, records, grid shift, source):
        each uncompressed LAS file's point records in place (a ``synth:`` input's from byte 0 of
        the records it generates), or the input-order spill pass 1 wrote (already shifted)."""
        if self._spilled is not None:
            return [(str(self._spilled), 0, self.point_count, (0, 0, 0), self.describe())]
        return [
            (
                s.info.path,
                0 if is_synth(s.info.path) else int(s.header.offset_to_point_data),
                int(s.info.point_count),
                tuple(int(v) for v in shift),
                s.info.path,
            )
            for s, shift in zip(self.sources, self.shifts)
        ]

    def remove_spill(self) -> None:
        if self._spilled is not None:
            self._spilled.unlink(missing_ok=True)
            self._spilled = None

    def close(self) -> None:
        for s in self.sources:
            s.close()


def _fmt(v) -> str:
    """(0.001, 0.001, 0.001), not numpy 2's (np.float64(0.001), ...)."""
    return "(" + ", ".join(f"{float(x):g}" for x in v) + ")"


def _check_agrees(first: PointSource, other: PointSource) -> None:
    a, b = first.info, other.info
    if not np.allclose(a.scale, b.scale, rtol=1e-12, atol=0):
        raise UserError(
            f"{b.path}: its scale {_fmt(b.scale)} differs from {a.path}'s {_fmt(a.scale)}; "
            f"tiles of one cloud must share a scale."
        )
    if (a.crs_wkt or None) != (b.crs_wkt or None) or (a.crs_wkt is None and a.crs_geotiff_keys != b.crs_geotiff_keys):
        raise UserError(f"{b.path}: its CRS differs from {a.path}'s; tiles of one cloud must share a CRS.")
    if first.raw_dtype != other.raw_dtype:
        raise UserError(
            f"{b.path}: its point layout ({b.format}) differs from {a.path}'s ({a.format}); "
            f"build them as separate clouds or convert them to one point format."
        )


def open_inputs(paths: list[str], *, strict: bool = False, attributes=None, scale=None, columns=None) -> Inputs:
    if not paths:
        raise UserError("no input files given.")
    seen: dict[Path, str] = {}
    for p in paths:
        key = Path(p).resolve()
        if key in seen:
            raise UserError(f"{p}: given twice (as {seen[key]}); each input file counts once.")
        seen[key] = p
    options = {}
    if strict:
        options["strict"] = True
    if scale is not None:
        options["scale"] = scale
    if columns is not None:
        options["columns"] = columns
    sources = []
    try:
        for p in paths:
            s = open_synth(p) if is_synth(p) else open_source(p, **_accepted(p, options))
            s.narrow(tuple(attributes) if attributes else None)
            sources.append(s)
        return Inputs(sources)
    except BaseException:
        for s in sources:
            s.close()
        raise


def _accepted(path: str, options: dict) -> dict:
    """LAS files are already quantized: scale/strict options apply to float formats only."""
    if Path(path).suffix.lower() in (".las", ".laz"):
        return {}
    return options
