"""LAS/LAZ 1.0-1.4 and COPC inputs, every point format, through laspy (+ lazrs for LAZ).

The raw record is the file's own packed point record, so the spill keeps every bit exactly
(bit fields, extra bytes); bit fields are unpacked only in :meth:`LasSource.decode`.
"""

from __future__ import annotations

import base64
import io
import math
import os
import struct
from collections.abc import Iterator

import laspy
import numpy as np
from laspy.point.dims import COMPOSED_FIELDS

from .base import Attribute, PointSource, SourceError, SourceInfo, require_file

COORDS = ("X", "Y", "Z")
VLR_HEADER_BYTES = 54
EVLR_HEADER_BYTES = 60
CRS_RECORDS = {
    ("LASF_Projection", 2112),
    ("LASF_Projection", 34735),
    ("LASF_Projection", 34736),
    ("LASF_Projection", 34737),
}


def _vlr_bytes(vlr) -> bytes:
    if hasattr(vlr, "record_data_bytes"):
        return bytes(vlr.record_data_bytes())
    return bytes(getattr(vlr, "record_data", b""))


class LasSource(PointSource):
    def __init__(self, path: str):
        p = require_file(path)
        self.path = str(p)
        _check_record_counts(self.path)
        try:
            self._reader = laspy.open(self.path)
        except Exception as exc:  # laspy raises many types for a bad header
            raise SourceError(f"{self.path}: not a readable LAS/LAZ file ({_why(exc)}).") from None
        h = self._reader.header
        self.header = h
        if h.point_count == 0:
            raise SourceError(f"{self.path}: the LAS header declares zero points.")
        _require_grid(self.path, h)
        compressed = self.path.lower().endswith(".laz") or h.are_points_compressed
        if not compressed:
            need = h.offset_to_point_data + h.point_count * h.point_format.size
            have = os.path.getsize(self.path)
            if have < need:
                raise SourceError(
                    f"{self.path}: truncated: the header declares {h.point_count:,} points "
                    f"({need:,} bytes) but the file has {have:,} bytes."
                )
        held = _points_held(self.path, h, compressed)
        if held > h.point_count:
            raise SourceError(
                f"{self.path}: its header declares {h.point_count:,} points but the file holds {held:,}, "
                f"so the header is stale; rewrite it (e.g. las2las) before building."
            )
        _check_offsets(self.path, h.scales, h.offsets)
        self.raw_dtype = h.point_format.dtype()
        sample = laspy.PackedPointRecord.zeros(1, h.point_format)
        # Bytes a record has beyond its point format with no descriptor laspy shows as an array
        # per point: kept in the raw record, not made an attribute.
        self._dims = [d for d in h.point_format.dimension_names if d not in COORDS and np.asarray(sample[d]).ndim == 1]
        # Scalar extra bytes are kept as their stored integers (laspy would scale them to
        # float64), with their descriptors, so an export restores them byte for byte.
        self._raw_extra = {d.name for d in h.point_format.extra_dimensions if d.num_elements == 1}
        self.attributes = tuple(
            Attribute(d, self.raw_dtype[d] if d in self._raw_extra else np.asarray(sample[d]).dtype) for d in self._dims
        )
        self._bits = bit_fields(h.point_format)
        extra_bytes = [
            {
                "name": d.name,
                "type": np.dtype(d.dtype).str,
                "description": _text(d.description),
                "scales": None if d.scales is None else [float(v) for v in d.scales],
                "offsets": None if d.offsets is None else [float(v) for v in d.offsets],
            }
            for d in h.point_format.extra_dimensions
            if d.name in self._raw_extra
        ]
        wkt = None
        geokeys = None
        crs_vlrs = []
        for vlr in list(h.vlrs) + list(h.evlrs or []):
            key = (vlr.user_id.rstrip("\0"), vlr.record_id)
            if key not in CRS_RECORDS:
                continue
            data = _vlr_bytes(vlr)
            crs_vlrs.append(
                {
                    "user_id": key[0],
                    "record_id": key[1],
                    "description": _text(vlr.description),
                    "data": base64.b64encode(data).decode(),
                }
            )
            if key[1] == 2112 and wkt is None:
                wkt = data.rstrip(b"\0").decode("utf-8", "replace") or None
            if key[1] == 34735:
                geokeys = tuple(int(v) for v in np.frombuffer(data[: len(data) // 2 * 2], dtype="<u2"))
        is_copc = any(getattr(v, "record_id", None) == 1 and v.user_id.rstrip("\0") == "copc" for v in h.vlrs)
        kind = "COPC" if is_copc else ("LAZ" if compressed else "LAS")
        self.info = SourceInfo(
            path=self.path,
            format=f"{kind} {h.version} point format {h.point_format.id}",
            point_count=int(h.point_count),
            scale=tuple(float(s) for s in h.scales),
            offset=tuple(float(o) for o in h.offsets),
            bounds_min=tuple(float(v) for v in h.mins),
            bounds_max=tuple(float(v) for v in h.maxs),
            crs_wkt=wkt,
            crs_geotiff_keys=geokeys,
            las_point_format=int(h.point_format.id),
            las_version=str(h.version),
            extra={"crs_vlrs": crs_vlrs, "extra_bytes": extra_bytes},
        )

    def chunks(self, chunk_points: int) -> Iterator[np.ndarray]:
        # Reopen so a source can be streamed more than once (pass 1 samples, pass 2 spills).
        try:
            with laspy.open(self.path) as reader:
                got = 0
                for rec in reader.chunk_iterator(chunk_points):
                    arr = rec.array
                    got += len(arr)
                    yield arr
        except SourceError:
            raise
        except Exception as exc:
            raise SourceError(f"{self.path}: corrupt or truncated point data ({_why(exc)}).") from None
        if got < self.info.point_count:
            raise SourceError(
                f"{self.path}: truncated: the header declares {self.info.point_count:,} points "
                f"but only {got:,} could be read."
            )

    @property
    def uncompressed(self) -> bool:
        return self.info.format.startswith("LAS ")

    def sample_blocks(self, n_blocks: int, block: int) -> np.ndarray:
        """Raw records of ``n_blocks`` runs of ``block`` points spread evenly over the file.

        Reading a few hundred thousand records by seeking costs a fraction of a full pass; runs
        (not single records) keep each read a contiguous one. Uncompressed LAS only.
        """
        h = self.header
        size, first, n = h.point_format.size, h.offset_to_point_data, int(h.point_count)
        starts = np.unique(np.linspace(0, max(n - block, 0), max(n_blocks, 1)).astype(np.int64))
        parts = []
        with open(self.path, "rb") as fh:
            for s in starts:
                fh.seek(first + int(s) * size)
                count = min(block, n - int(s))
                parts.append(np.frombuffer(fh.read(count * size), dtype=self.raw_dtype, count=count))
        return np.concatenate(parts) if parts else np.empty(0, self.raw_dtype)

    def decode(self, raw: np.ndarray) -> dict[str, np.ndarray]:
        """Stored fields and extra bytes as they are; each bit field from its byte, read out of
        the records once for all of its fields (laspy reads the records again for each field, and
        a field read is a pass over every record: 40 % of the decode)."""
        out, bytes_read = {}, {}
        for a in self.attributes:
            if a.name in self._bits:
                byte, mask, shift = self._bits[a.name]
                if byte not in bytes_read:
                    bytes_read[byte] = np.ascontiguousarray(raw[byte])
                out[a.name] = ((bytes_read[byte] & mask) >> shift).astype(a.dtype, copy=False)
            else:
                out[a.name] = np.ascontiguousarray(raw[a.name], dtype=a.dtype)
        return out

    def rgb_bits(self, raw: np.ndarray) -> int:
        names = raw.dtype.names or ()
        if "red" not in names:
            return 16
        peak = max(int(raw[c].max(initial=0)) for c in ("red", "green", "blue"))
        return 16 if peak > 255 else 8

    def close(self) -> None:
        self._reader.close()


def bit_fields(point_format) -> dict[str, tuple[str, np.uint8, np.uint8]]:
    """Each bit field of the point format: the record byte holding it, its mask in that byte and
    the shift that brings it down to bit 0."""
    return {
        sub.name: (byte, np.uint8(sub.mask), np.uint8((sub.mask & -sub.mask).bit_length() - 1))
        for byte, subs in COMPOSED_FIELDS[point_format.id].items()
        for sub in subs
    }


def _require_grid(path: str, h) -> None:
    """Refuses a scale or offset the int32 grid cannot stand on: world = X * scale + offset.

    A negative scale inverts every box the builder computes, a zero one collapses the cloud to
    its offset and a non-finite one makes every coordinate NaN; none of them is a real survey.
    """
    for axis, scale, offset in zip("XYZ", h.scales, h.offsets):
        if not (math.isfinite(float(scale)) and float(scale) > 0):
            raise SourceError(
                f"{path}: the LAS header's {axis} scale is {float(scale):g}; it must be a positive number."
            )
        if not math.isfinite(float(offset)):
            raise SourceError(
                f"{path}: the LAS header's {axis} offset is {float(offset):g}; it must be a finite number."
            )


def _points_held(path: str, h, compressed: bool) -> int:
    """How many point records the file holds, whatever its header declares.

    A writer that was interrupted, or one that rewrote the points but not the header, leaves a
    header that counts fewer points than follow it; building from the header would lose the rest
    without a word. Uncompressed records are counted from the bytes up to the first EVLR (a
    trailing partial record is padding). A LAZ's chunk table lists each chunk's count where
    chunks vary in size (COPC); where they have a fixed size it bounds the count, and decoding
    pins it down with the points' bytes cut off where the chunk table starts, so that decoding
    past the last point runs out of bytes instead of reading the table as points.
    """
    end = int(h.start_of_first_evlr) if getattr(h, "number_of_evlrs", 0) else os.path.getsize(path)
    declared = int(h.point_count)
    if not compressed:
        return max((end - int(h.offset_to_point_data)) // h.point_format.size, 0)
    try:
        import lazrs

        vlr = next(v for v in h.vlrs if v.record_id == 22204 and v.user_id.rstrip("\0") == "laszip encoded")
        laz_vlr = lazrs.LazVlr(vlr.record_data)
        chunk = laz_vlr.chunk_size()
        with open(path, "rb") as fh:
            fh.seek(int(h.offset_to_point_data))
            table_at = int(np.frombuffer(fh.read(8), "<i8")[0])
            raw = _Bounded(fh, end)
            points = io.BufferedReader(raw, 1 << 16)
            points.seek(int(h.offset_to_point_data))
            table = lazrs.read_chunk_table(points, laz_vlr)
            if chunk == 2**32 - 1:
                return int(sum(c[0] for c in table))
            points.seek(int(h.offset_to_point_data))
            decompressor = lazrs.LasZipDecompressor(points, bytes(vlr.record_data))  # reads the table
            raw.end = table_at
            points.seek(0)  # far from what is buffered: drops the table's bytes read above

            def exists(index: int) -> bool:
                """Decodes from the chunk's first point: lazrs seeks inside a chunk point by point."""
                first = index // chunk * chunk
                try:
                    decompressor.seek(first)
                    decompressor.decompress_many(bytearray((index - first + 1) * h.point_format.size))
                except Exception:  # lazrs: "failed to fill whole buffer" past the last point
                    return False
                return True

            if not exists(declared):
                return declared
            low, high = declared + 1, len(table) * chunk  # exists(low - 1), not exists(high)
            while low < high:
                mid = (low + high) // 2
                low, high = (mid + 1, high) if exists(mid) else (low, mid)
            return low
    except Exception:  # no laszip VLR or an unreadable chunk table: reading the points reports it
        return declared


class _Bounded(io.RawIOBase):
    """A file read only up to ``end``, so a decoder sees the points' bytes and nothing after them."""

    def __init__(self, fh, end: int):
        self._fh, self.end = fh, end

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def seek(self, pos: int, whence: int = 0) -> int:
        if whence == 2:
            return self._fh.seek(self.end + pos)
        return self._fh.seek(pos, whence)

    def tell(self) -> int:
        return self._fh.tell()

    def readinto(self, b) -> int:
        room = max(self.end - self._fh.tell(), 0)
        return self._fh.readinto(memoryview(b)[:room])


def _check_record_counts(path: str) -> None:
    """The header's VLR and EVLR counts against the bytes the file has for them.

    laspy reads as many records as the header declares, past the end of the file if need be, so a
    damaged count (billions) would read empty records for hours instead of failing."""
    with open(path, "rb") as fh:
        head = fh.read(247)
        size = os.fstat(fh.fileno()).st_size
    if len(head) < 104:
        return  # too short for a header: laspy says so
    header_size, point_data, vlrs = struct.unpack_from("<HII", head, 94)
    room = max(point_data - header_size, 0) // VLR_HEADER_BYTES
    if vlrs > room:
        raise SourceError(
            f"{path}: the header declares {vlrs:,} VLRs but there are {max(point_data - header_size, 0):,} bytes "
            f"between the header and the point data (room for {room:,})."
        )
    if head[25:26] >= b"\x04" and len(head) == 247:
        start, evlrs = struct.unpack_from("<QI", head, 235)
        room = max(size - start, 0) // EVLR_HEADER_BYTES
        if evlrs > room:
            raise SourceError(
                f"{path}: the header declares {evlrs:,} extended VLRs at byte {start:,} but the file "
                f"has room for {room:,} there."
            )


def _check_offsets(path: str, scales, offsets) -> None:
    """Offsets a float64 world coordinate can hold to the grid step: beyond ``scale * 2**48`` the
    spacing of doubles near the offset approaches the step, points collapse onto each other and
    the tree's boxes and splits stop meaning anything. (A scale that is not positive and finite,
    and an offset that is not finite, are refused first, by :func:`_require_grid`.)"""
    for axis, scale, offset in zip("xyz", scales, offsets):
        with np.errstate(over="ignore"):  # a huge scale: inf, which no offset reaches
            room = scale * 2.0**48
        if np.isfinite(scale) and scale > 0 and abs(offset) >= room:
            raise SourceError(
                f"{path}: the header's {axis} offset {offset:g} is too large for its scale {scale:g}: "
                f"world coordinates would not hold the grid step."
            )


def _text(value) -> str:
    """A VLR's description as text: laspy hands undecodable ones over as bytes."""
    return value.decode("utf-8", "replace").rstrip("\0") if isinstance(value, bytes) else value


def _why(exc: Exception) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__
