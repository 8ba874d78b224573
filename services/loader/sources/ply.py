"""PLY inputs (ascii, binary little/big endian): the ``vertex`` element as a :class:`FloatSource`.

Why only plyfile's header parser: the vertices are read here, binary ones memory-mapped from the
data offset the header gives and ascii ones a block of lines at a time (:mod:`.text_lines`), so
neither sits in memory whole. A file pcvr cannot read as points (no vertex element, list
properties, no x/y/z, zero vertices, a binary file shorter than its header says) is refused with
one sentence when it is opened.
"""

from __future__ import annotations

import os
from collections.abc import Iterator

import numpy as np

from .base import SourceError, require_file
from .float_source import FloatSource
from .text_lines import line_blocks, parse_block, skip_lines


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
        if self._count < 0:
            raise SourceError(f"{self.path}: the PLY header declares {self._count:,} vertices.")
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
                raise SourceError(
                    f"{self.path}: elements with list properties come before 'vertex'; "
                    f"pcvr reads binary PLY files whose vertices come first."
                )
            self._data_start = data_start + sum(int(e.count) * e.dtype(self._order).itemsize for e in before)
            need = self._data_start + self._count * self._dtype.itemsize
            have = os.path.getsize(p)
            if have < need:
                raise SourceError(
                    f"{self.path}: truncated: the header declares {self._count:,} vertices "
                    f"({need:,} bytes) but the file has {have:,} bytes."
                )
        kind = (
            "ascii"
            if self._ascii
            else {"<": "binary_little_endian", ">": "binary_big_endian"}.get(self._order, "binary")
        )
        self._setup(f"PLY {kind}", self._count, scale, strict)

    def _blocks(self, n: int) -> Iterator[dict[str, np.ndarray]]:
        if not self._ascii:
            mm = np.memmap(self.path, dtype=self._dtype, mode="r", offset=self._data_start, shape=(self._count,))
            for lo in range(0, self._count, n):
                part = mm[lo : lo + n]
                yield {k: np.asarray(part[k]).astype(self._dtype[k].newbyteorder("="), copy=True) for k in self._props}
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
                if len(values) < lines:  # blank lines are not vertices
                    raise SourceError(
                        f"{self.path}: line {line:,} and the following lines hold blank lines among the vertices."
                    )
                yield {k: values[:, i] for i, k in enumerate(self._props)}
                done += lines
                line += lines
            if done < self._count:
                raise SourceError(
                    f"{self.path}: truncated: the header declares {self._count:,} vertices "
                    f"but the file ends after {done:,}."
                )


def _first_line(exc: Exception) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__
