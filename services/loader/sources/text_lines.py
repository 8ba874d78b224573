"""Numeric text read in blocks of whole lines: what the ascii PLY and the XYZ/TXT/CSV readers share.

Why blocks and not lines: a text survey has hundreds of millions of lines, and one Python step
per line would be the whole build's time; lines are found by counting newlines in bytes, parsed
by pyarrow or numpy a block at a time, and only a block that both refuse is walked line by line,
to name the bad line in the error.
"""

from __future__ import annotations

import io
import warnings
from collections.abc import Iterator

import numpy as np
import pyarrow as pa
import pyarrow.csv as pcsv

from .base import SourceError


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
            t = pcsv.read_csv(
                io.BytesIO(data),
                read_options=pcsv.ReadOptions(column_names=names),
                parse_options=pcsv.ParseOptions(delimiter=" "),
                convert_options=pcsv.ConvertOptions(
                    column_types={c: pa.float64() for c in names}, null_values=[], strings_can_be_null=False
                ),
            )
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
                raise SourceError(
                    f"{path}: line {first_line + i:,} has a non-numeric value {t.decode('latin-1')!r}."
                ) from None
        if len(tokens) != ncols:
            raise SourceError(
                f"{path}: line {first_line + i:,} has {len(tokens)} value{'s' if len(tokens) != 1 else ''}, "
                f"expected {ncols}."
            )
        rows.append(tokens)
    return np.array(rows, dtype=np.bytes_).astype(np.float64).reshape(len(rows), ncols)
