"""GPU point layouts: what one point of a loaded node looks like in shared memory and on the GPU.

The loader reads only the dataset columns the active colour scheme needs (see
:func:`columns_for_scheme`) and writes, per node, positions as float32 *relative to the node's
origin* (the node's bounding-box centre, float64 on the CPU) followed by one packed colour
attribute. The render process uploads the same bytes unchanged. Keeping the float64 origin on the
CPU is what makes UTM-scale coordinates (1e6..1e7 m) render without jitter at 1 mm.

A slot's bytes: ``positions[count, 3] float32`` then ``attribute[count]`` of :data:`ATTRIBUTE_DTYPE`
for the layout (nothing for layouts without an attribute), each section padded to 16 bytes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: colour scheme -> dataset columns to read (besides X, Y, Z)
SCHEME_COLUMNS: dict[str, tuple[str, ...]] = {
    "rgb": ("red", "green", "blue"),
    "classification": ("classification",),
    "intensity": ("intensity",),
    "elevation": (),  # from z in the shader
    "return_number": ("return_number", "number_of_returns"),
    "level": (),  # from the node's depth, a per-draw value
}

#: colour scheme -> layout name (how the attribute is packed for the GPU)
SCHEME_LAYOUT: dict[str, str] = {
    "rgb": "rgba8",
    "classification": "u8",
    "intensity": "u16",
    "elevation": "none",
    "return_number": "u8x2",
    "level": "none",
}

#: layout -> numpy dtype of the packed attribute per point (None: no attribute section)
ATTRIBUTE_DTYPE: dict[str, np.dtype | None] = {
    "rgba8": np.dtype((np.uint8, 4)),
    "u8": np.dtype(np.uint8),
    "u16": np.dtype(np.uint16),
    "u8x2": np.dtype((np.uint8, 2)),
    "none": None,
}

ALIGN = 16


def _pad(n: int) -> int:
    return (n + ALIGN - 1) // ALIGN * ALIGN


def columns_for_scheme(scheme: str, available: tuple[str, ...] | None = None) -> tuple[str, ...]:
    """Columns to read for ``scheme``; when the dataset lacks them the scheme falls back to none."""
    cols = SCHEME_COLUMNS[scheme]
    if available is not None and any(c not in available for c in cols):
        return ()
    return cols


@dataclass(frozen=True)
class SlotLayout:
    """Byte layout of one node in a shared-memory slot (and in the GPU buffer)."""

    layout: str
    count: int

    @property
    def position_bytes(self) -> int:
        return _pad(self.count * 12)

    @property
    def attribute_bytes(self) -> int:
        dt = ATTRIBUTE_DTYPE[self.layout]
        return 0 if dt is None else _pad(self.count * dt.itemsize)

    @property
    def nbytes(self) -> int:
        return self.position_bytes + self.attribute_bytes

    def views(self, buf) -> tuple[np.ndarray, np.ndarray | None]:
        """(positions (count, 3) float32, attribute or None) as views into ``buf``."""
        mv = memoryview(buf)
        pos = np.frombuffer(mv[: self.count * 12], dtype=np.float32).reshape(self.count, 3)
        dt = ATTRIBUTE_DTYPE[self.layout]
        if dt is None:
            return pos, None
        start = self.position_bytes
        attr = np.frombuffer(mv[start : start + self.count * dt.itemsize], dtype=dt.base if dt.shape else dt)
        if dt.shape:
            attr = attr.reshape((self.count,) + dt.shape)
        return pos, attr


def pack_attribute(layout: str, columns: dict[str, np.ndarray], rgb_bits: int = 16) -> np.ndarray | None:
    """Pack dataset columns into the layout's attribute array.

    ``rgb_bits`` is the dataset's colour depth (``DatasetMeta.rgb_bits``): LAS colours are 16-bit
    fields, but many writers store 8-bit values in them, so the build records which it saw.
    """
    if layout == "none":
        return None
    if layout == "rgba8":
        r, g, b = (np.asarray(columns[c]) for c in ("red", "green", "blue"))
        n = len(r)
        out = np.empty((n, 4), dtype=np.uint8)
        shift = 8 if rgb_bits > 8 else 0
        out[:, 0] = r >> shift
        out[:, 1] = g >> shift
        out[:, 2] = b >> shift
        out[:, 3] = 255
        return out
    if layout == "u8":
        return np.asarray(columns["classification"], dtype=np.uint8)
    if layout == "u16":
        return np.asarray(columns["intensity"], dtype=np.uint16)
    if layout == "u8x2":
        out = np.empty((len(columns["return_number"]), 2), dtype=np.uint8)
        out[:, 0] = columns["return_number"]
        out[:, 1] = columns["number_of_returns"]
        return out
    raise KeyError(layout)
