"""E57 inputs (ASTM E2807, terrestrial scanners) through pye57's libE57Format binding.

An E57 file holds several scans, each in its own scanner frame with a pose (rotation quaternion
+ translation) into the file's frame; the cloud is every scan's points after its pose, in one
grid. Points are read a chunk at a time through libE57's compressed-vector reader, so a scan of
any size streams (pye57's ``read_scan`` would load a whole scan at once). Cartesian and spherical
scans are both read. Points flagged invalid (``*InvalidState`` != 0: no return in that direction
of a gridded scan) are not measurements: they are always dropped, even in strict mode, and
counted in ``dropped_invalid``; NaN/inf coordinates of valid points follow the usual rules. Intensity is rescaled from the file's declared
limits to 0..65535; 8-bit colour stays 0..255 (``rgb_bits`` 8).

The 48-byte physical header is checked here before libE57 opens the file (:func:`check_header`):
libE57 refuses a bad one too, but in words that do not say which field is wrong (a wrong version
read as "it may be truncated"), and a header is most of what damage to a file's start does.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator

import numpy as np

from .base import SourceError, require_file
from .float_source import FloatSource

CARTESIAN = ("cartesianX", "cartesianY", "cartesianZ")
SPHERICAL = ("sphericalRange", "sphericalAzimuth", "sphericalElevation")
COLOURS = {"colorRed": "red", "colorGreen": "green", "colorBlue": "blue"}
HEADER_FORMAT = "<8sIIQQQQ"  # signature, major, minor, file length, XML offset, XML length, page size
HEADER_BYTES = struct.calcsize(HEADER_FORMAT)  # 48
PAGE, PAYLOAD = 1024, 1020  # an E57 page: 1020 bytes of payload and a 4-byte CRC-32C


def check_header(path: str, head: bytes, size: int) -> None:
    """SourceError naming what is wrong with the E57 header ``head`` (a file of ``size`` bytes):
    the signature, version 1.0, 1024-byte pages, the length it gives, the XML section inside it."""
    if head[:8] != b"ASTM-E57":
        raise SourceError(f"{path}: not an E57 file (it does not start with 'ASTM-E57').")
    if len(head) < HEADER_BYTES:
        raise SourceError(f"{path}: {size} bytes, shorter than the {HEADER_BYTES}-byte E57 header (truncated).")
    _, major, minor, length, xml_offset, xml_length, page = struct.unpack(HEADER_FORMAT, head[:HEADER_BYTES])
    if (major, minor) != (1, 0):
        raise SourceError(f"{path}: E57 version {major}.{minor}; pcvr reads E57 1.0 (ASTM E2807).")
    if page != PAGE:
        raise SourceError(f"{path}: its E57 header gives a page size of {page} bytes; E57 pages are {PAGE}.")
    if length != size:
        how = "truncated" if size < length else "it has bytes beyond its end"
        raise SourceError(f"{path}: its E57 header gives a length of {length} bytes, the file has {size} ({how}).")
    in_page = xml_offset % PAGE
    # the XML's last byte, in physical bytes: the checksums of the pages it crosses count too
    end = (
        (xml_offset // PAGE) * PAGE
        + ((in_page + xml_length - 1) // PAYLOAD) * PAGE
        + (in_page + xml_length - 1) % PAYLOAD
    )
    if xml_offset < HEADER_BYTES or in_page >= PAYLOAD or xml_length == 0 or end >= size:
        raise SourceError(
            f"{path}: its E57 header puts the XML section at bytes {xml_offset}..+{xml_length}, "
            f"outside the file's {size} bytes of pages."
        )


class E57Source(FloatSource):
    dropped_invalid = 0  # points flagged invalid by the scanner, last pass

    def __init__(self, path: str, scale=None, strict: bool = False, **_ignored):
        import pye57

        p = require_file(path)
        self.path = str(p)
        with open(p, "rb") as fh:
            check_header(self.path, fh.read(HEADER_BYTES), p.stat().st_size)
        try:
            self._e57 = pye57.E57(self.path)
            self._scans = [self._describe(i) for i in range(self._e57.scan_count)]
        except SourceError:
            raise
        except Exception as exc:  # libE57 raises its own exception types for damaged files
            raise SourceError(f"{self.path}: not a readable E57 file ({_why(exc)}).") from None
        total = sum(s["count"] for s in self._scans)
        if total == 0:
            raise SourceError(f"{self.path}: contains no points (it has {len(self._scans)} scans, all empty).")
        self._has_colour = any(s["colour"] for s in self._scans)
        self._has_intensity = any(s["intensity"] is not None for s in self._scans)
        self._xyz = ("x", "y", "z")
        self._fields = [(k, np.dtype("f8")) for k in self._xyz]
        ranges = {}
        if self._has_colour:
            self._fields += [(n, np.dtype("f8")) for n in ("red", "green", "blue")]
            top = max(s["colour_max"] for s in self._scans if s["colour"])
            ranges.update({n: top for n in ("red", "green", "blue")})
        if self._has_intensity:
            self._fields.append(("intensity", np.dtype("f8")))
            ranges["intensity"] = 1.0  # normalised to 0..1 in _blocks
        self._setup(
            f"E57 ({len(self._scans)} scan{'s' if len(self._scans) != 1 else ''})",
            total,
            scale,
            strict,
            native_ranges=ranges,
        )

    def _describe(self, i: int) -> dict:
        from pye57 import libe57

        h = self._e57.get_header(i)
        fields = set(h.point_fields)
        if set(CARTESIAN) <= fields:
            coords = CARTESIAN
        elif set(SPHERICAL) <= fields:
            coords = SPHERICAL
        else:
            raise SourceError(f"{self.path}: scan {i} has neither cartesian nor spherical coordinates.")
        proto = libe57.StructureNode(h.points.prototype())
        intensity = None
        if "intensity" in fields:
            lo, hi = _limits(h, proto, "intensity", ("intensityLimits", "intensityMinimum", "intensityMaximum"))
            intensity = (lo, hi if hi > lo else lo + 1.0)
        colour = all(c in fields for c in COLOURS)
        colour_max = 255.0
        if colour:
            colour_max = max(_limits(h, proto, c, ("colorLimits", f"{c}Minimum", f"{c}Maximum"))[1] for c in COLOURS)
        invalid = "cartesianInvalidState" if coords == CARTESIAN else "sphericalInvalidState"
        rotation, translation = self._pose(h, i)
        return {
            "header": h,
            "count": int(h.point_count),
            "coords": coords,
            "intensity": intensity,
            "colour": colour,
            "colour_max": colour_max or 255.0,
            "invalid": invalid if invalid in fields else None,
            "rotation": rotation,
            "translation": translation,
        }

    def _pose(self, h, i: int) -> tuple[np.ndarray | None, np.ndarray | None]:
        """Scan ``i``'s rotation matrix and translation, read by name: pye57's ``translation`` and
        ``rotation_matrix`` take the children in file order, so a pose missing ``y`` or listing
        ``z`` first was read as two values or the wrong axes. A part that is absent is the
        identity; one missing a component, non-finite, or a zero quaternion is one sentence."""
        if not h.has_pose():
            return None, None
        pose = h.node["pose"]
        parts = {}
        for name, keys in (("rotation", "wxyz"), ("translation", "xyz")):
            try:
                part = pose[name]
            except Exception:
                continue
            values = []
            for k in keys:
                try:
                    values.append(float(part[k].value()))
                except Exception:
                    raise SourceError(
                        f"{self.path}: scan {i}'s pose {name} has no number {k} (it needs {', '.join(keys)})."
                    ) from None
            if not np.isfinite(values).all():
                raise SourceError(f"{self.path}: scan {i}'s pose {name} is not finite ({values}).")
            parts[name] = np.array(values)
        q = parts.get("rotation", np.array([1.0, 0.0, 0.0, 0.0]))
        norm = float(np.sqrt((q * q).sum()))
        if norm == 0.0:
            raise SourceError(f"{self.path}: scan {i}'s pose rotation is the zero quaternion (no rotation).")
        w, x, y, z = q / norm
        r = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
            ]
        )
        return r, parts.get("translation", np.zeros(3))

    def _blocks(self, n: int) -> Iterator[dict[str, np.ndarray]]:
        from pye57 import libe57

        self.dropped_invalid = 0
        for s in self._scans:
            if s["count"] == 0:
                continue
            names = (
                list(s["coords"])
                + (["intensity"] if s["intensity"] else [])
                + (list(COLOURS) if s["colour"] else [])
                + ([s["invalid"]] if s["invalid"] else [])
            )
            cap = max(1, min(n, s["count"]))
            arrays = {k: np.empty(cap, np.int8 if k == s["invalid"] else np.float64) for k in names}
            bufs = libe57.VectorSourceDestBuffer()
            for k in names:
                bufs.append(libe57.SourceDestBuffer(self._e57.image_file, k, arrays[k], cap, True, True))
            try:
                reader = s["header"].points.reader(bufs)
            except Exception as exc:
                raise SourceError(f"{self.path}: cannot read its points ({_why(exc)}).") from None
            try:
                while True:
                    try:
                        got = reader.read()
                    except Exception as exc:
                        raise SourceError(f"{self.path}: corrupt or truncated point data ({_why(exc)}).") from None
                    if got == 0:
                        break
                    part = {k: v[:got].copy() for k, v in arrays.items()}
                    if s["invalid"]:
                        valid = part.pop(s["invalid"]) == 0
                        self.dropped_invalid += got - int(np.count_nonzero(valid))
                        part = {k: v[valid] for k, v in part.items()}
                    yield self._frame(s, part)
            finally:
                reader.close()

    def _frame(self, s: dict, a: dict) -> dict[str, np.ndarray]:
        """One read of a scan -> file-frame x/y/z (pose applied) and 0..1 / native attributes."""
        c = [a[k] for k in s["coords"]]
        if s["coords"] == SPHERICAL:
            r, az, el = c
            c = [r * np.cos(el) * np.cos(az), r * np.cos(el) * np.sin(az), r * np.sin(el)]
        if s["rotation"] is not None:
            # by columns, not ``xyz @ R.T``: a (n, 3) x (3, 3) BLAS call ran 8x slower than the
            # arithmetic (thread start-up on a busy machine) and was the reader's slowest line
            r, t = np.asarray(s["rotation"], np.float64), np.asarray(s["translation"], np.float64)
            c = [r[i, 0] * c[0] + r[i, 1] * c[1] + r[i, 2] * c[2] + t[i] for i in range(3)]
        out = {"x": c[0], "y": c[1], "z": c[2]}
        n = len(c[0])
        if self._has_intensity:
            lo, hi = s["intensity"] or (0.0, 1.0)
            out["intensity"] = (a["intensity"] - lo) / (hi - lo) if s["intensity"] else np.zeros(n)
        if self._has_colour:
            for k, name in COLOURS.items():
                out[name] = a[k] if s["colour"] else np.zeros(n)
        return out

    def close(self) -> None:
        e = getattr(self, "_e57", None)
        if e is not None:
            e.close()
            self._e57 = None


def _limits(h, proto, field: str, limits: tuple[str, str, str]) -> tuple[float, float]:
    """A field's range: the scan's ``*Limits`` structure, else the prototype node's bounds."""
    try:
        node = h.node[limits[0]]
        return float(node[limits[1]].value()), float(node[limits[2]].value())
    except Exception:
        pass
    try:
        node = proto[field]
        return float(node.minimum()), float(node.maximum())
    except Exception:
        return 0.0, 1.0 if field == "intensity" else 255.0


def _why(exc: Exception) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__
