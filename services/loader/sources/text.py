"""XYZ / TXT / CSV / PTS inputs: delimited numeric text, streamed through pyarrow.csv.

Why pyarrow: its multi-threaded C++ parser reads text an order of magnitude faster than numpy and
streams it in blocks (``open_csv``), so a 100 GB export never sits in memory. Scanners write text
in many dialects, so the reader looks at the first lines to find

* the delimiter (comma, semicolon, tab or space), and whether the spacing is irregular (aligned
  columns, leading blanks) -- then lines are split on any whitespace by :func:`parse_block`,
  because a one-character delimiter would see empty fields between repeated blanks;
* a header line (any non-numeric field), leading ``#``/``//`` comments and a PTS point-count line;
* which column is what: header names (x, y, z, red/r, intensity/i, classification/class, ...),
  the ``columns`` option (``"x,y,z,_,intensity"`` by position, or ``"x=0,y=1,z=2,intensity=5"`` by
  index or header name), or, without either, the usual layouts by column count (3: xyz,
  4: xyz+intensity, 6: xyz+rgb, 7: PTS xyz+intensity+rgb).
"""

from __future__ import annotations

import re
from collections.abc import Iterator

import numpy as np
import pyarrow as pa
import pyarrow.csv as pcsv

from .base import SourceError, require_file
from .float_source import FloatSource, las_name
from .text_lines import line_blocks, parse_block, skip_lines

DELIMITERS = (",", ";", "\t", " ")
DEFAULT_LAYOUTS = {3: "x,y,z", 4: "x,y,z,intensity", 6: "x,y,z,red,green,blue", 7: "x,y,z,intensity,red,green,blue"}
SKIP = {"", "_", "-", "skip"}
DECIMAL_COMMA = re.compile(r"^[-+]?\d+,\d+([eE][-+]?\d+)?$")


def _is_number(token: str) -> bool:
    try:
        float(token)
        return True
    except ValueError:
        return False


class TextSource(FloatSource):
    def __init__(
        self,
        path: str,
        scale=None,
        strict: bool = False,
        columns: str | None = None,
        delimiter: str | None = None,
        **_ignored,
    ):
        p = require_file(path)
        self.path = str(p)
        with open(p, "rb") as fh:
            head = fh.read(1 << 16)
        if b"\0" in head:
            raise SourceError(f"{self.path}: is binary, not delimited text.")
        lines = head.decode("utf-8", "replace").splitlines()
        if len(head) == 1 << 16 and lines:
            lines = lines[:-1]  # the last line of the sample may be cut
        skip = 0
        while skip < len(lines) and (not lines[skip].strip() or lines[skip].lstrip().startswith(("#", "//"))):
            skip += 1
        body = lines[skip:]
        if not body:
            raise SourceError(f"{self.path}: contains no points (no data lines).")
        self._count = -1
        first = body[0].split()
        if len(first) == 1 and first[0].isdigit() and len(body) > 1 and len(body[1].split()) >= 3:
            self._count = int(first[0])  # PTS: the first line is the point count
            skip += 1
            body = body[1:]
        self._delim = delimiter or _detect(body[:50], self.path)
        self._whitespace = self._delim in (" ", "\t") and any(
            ln != ln.strip() or re.search(r"\s\s", ln) or (self._delim == " " and "\t" in ln) for ln in body[:50]
        )
        split = (lambda ln: ln.split()) if self._whitespace else (lambda ln: [t.strip() for t in ln.split(self._delim)])
        # European exports: "1,5;2,5;3,5" -- a semicolon delimiter with decimal commas
        self._decimal = (
            "," if self._delim == ";" and any(DECIMAL_COMMA.match(t) for ln in body[:6] for t in split(ln)) else "."
        )
        number = (lambda t: _is_number(t.replace(",", "."))) if self._decimal == "," else _is_number
        fields = split(body[0])
        header = None if all(number(t) for t in fields) else [t.strip().strip('"').strip("'") for t in fields]
        if header is not None:
            skip += 1
            if len(body) == 1:
                raise SourceError(f"{self.path}: contains no points (only a header line).")
            fields = split(body[1])
        elif skip and lines[skip - 1].lstrip().startswith(("//", "#")):
            # CloudCompare writes its header as a comment: "//X,Y,Z,R,G,B,Intensity"
            names = split(lines[skip - 1].lstrip().lstrip("/#").strip())
            if len(names) == len(fields) and not all(number(t) for t in names):
                header = [t.strip().strip('"').strip("'") for t in names]
        self._ncols = len(fields)
        self._skip = skip
        self._sample_line_len = max(8, len(head) // max(len(lines), 1))
        self._names = [f"c{i}" for i in range(self._ncols)]
        picked = self._columns(columns, header)  # [(index, name)]
        self._picked = picked
        self._fields = [(name, np.dtype("f8")) for _, name in picked]
        lower = {las_name(n): n for _, n in picked}
        missing = [c for c in "xyz" if c not in lower]
        if missing:
            raise SourceError(f'{self.path}: no {missing[0]!r} column (give the layout with columns="x,y,z,...").')
        self._xyz = tuple(lower[c] for c in "xyz")
        kind = {",": "comma", ";": "semicolon", "\t": "tab", " ": "space"}[self._delim]
        self._setup(f"text ({kind}-separated{', header' if header else ''})", self._count, scale, strict)

    def _columns(self, spec: str | None, header: list[str] | None) -> list[tuple[int, str]]:
        n = self._ncols
        if header is not None and len(header) != n:
            raise SourceError(
                f"{self.path}: the header has {len(header)} names but the first data line has {n} values."
            )
        if spec is None:
            if header is not None:
                return list(enumerate(header))
            layout = DEFAULT_LAYOUTS.get(n, "x,y,z" if n >= 3 else None)
            if layout is None:
                raise SourceError(
                    f"{self.path}: has {n} column{'s' if n != 1 else ''}; a point needs at least x, y and z."
                )
            names = layout.split(",")
            return list(enumerate(names)) + [(i, f"column{i}") for i in range(len(names), n)]
        items = [t.strip() for t in spec.split(",")]
        picked = []
        if all("=" in t for t in items if t):
            for t in items:
                name, _, where = (s.strip() for s in t.partition("="))
                if where.isdigit():
                    idx = int(where)
                elif header is not None and where in header:
                    idx = header.index(where)
                else:
                    raise SourceError(
                        f"{self.path}: columns option {t!r} names no column (use an index or a header name)."
                    )
                if idx >= n:
                    raise SourceError(f"{self.path}: columns option {t!r} points past the {n} columns of the file.")
                picked.append((idx, name))
        else:
            if len(items) > n:
                raise SourceError(f"{self.path}: the columns option names {len(items)} columns but the file has {n}.")
            picked = [(i, t) for i, t in enumerate(items) if t.lower() not in SKIP]
        return picked

    def _blocks(self, n: int) -> Iterator[dict[str, np.ndarray]]:
        if self._whitespace:
            yield from self._token_blocks(n)
            return
        block = int(min(max(n * self._sample_line_len * 1.2, 1 << 20), 256 << 20))
        used = {self._names[i]: name for i, name in self._picked}
        try:
            reader = pcsv.open_csv(
                self.path,
                read_options=pcsv.ReadOptions(skip_rows=self._skip, column_names=self._names, block_size=block),
                parse_options=pcsv.ParseOptions(delimiter=self._delim, ignore_empty_lines=True),
                convert_options=pcsv.ConvertOptions(
                    include_columns=list(used),
                    decimal_point=self._decimal,
                    column_types={c: pa.float64() for c in used},
                ),
            )
            for batch in reader:
                cols = {used[c]: batch.column(c).to_numpy(zero_copy_only=False) for c in used}
                for lo in range(0, batch.num_rows, n):
                    yield {k: v[lo : lo + n] for k, v in cols.items()}
        except pa.ArrowInvalid as exc:
            problem = _first_bad_line(
                self.path, self._skip, self._delim, len(self._names), self._decimal, [i for i, _ in self._picked]
            )
            raise SourceError(f"{self.path}: {problem or _csv_problem(str(exc), self._names)}.") from None

    def _token_blocks(self, n: int) -> Iterator[dict[str, np.ndarray]]:
        """Irregular whitespace: numpy's text parser on blocks of lines (pyarrow would see empty
        fields between repeated blanks)."""
        with open(self.path, "rb") as fh:
            skip_lines(fh, self._skip)
            line = self._skip + 1
            for block, lines in line_blocks(fh, n, line_len=self._sample_line_len):
                values = parse_block(block, lines, self._ncols, self.path, line, arrow=False)
                line += lines
                if len(values):
                    yield {name: values[:, i] for i, name in self._picked}


def _detect(lines: list[str], path: str) -> str:
    """The first delimiter that splits (nearly) every sample line into the same number (>= 3) of
    fields; a stray short line is left for the parser to report with its content."""
    lines = [ln for ln in lines if ln.strip()]
    for d in DELIMITERS:
        counts = [len(ln.split() if d == " " else ln.split(d)) for ln in lines]
        common = max(set(counts), key=counts.count)
        if common >= 3 and counts.count(common) >= 0.8 * len(counts):
            return d
    raise SourceError(
        f"{path}: no delimiter (comma, semicolon, tab or space) splits its lines into the same three or more columns."
    )


def _first_bad_line(path: str, skip: int, delim: str, ncols: int, decimal: str, columns: list[int]) -> str | None:
    """The first data line pyarrow refused, found by reading the file again line by line (only
    after a refusal, so a good file never pays for it), so the sentence names where it is."""
    with open(path, "rb") as fh:
        for number, raw in enumerate(fh, start=1):
            if number <= skip or not raw.strip():
                continue
            text = raw.decode("utf-8", "replace").rstrip("\r\n")
            fields = text.split(delim)
            if len(fields) != ncols:
                values = f"{len(fields)} value{'s' if len(fields) != 1 else ''}"
                return f"line {number:,} has {values} where {ncols} were expected ({text[:40]!r})"
            for column, field in enumerate(fields):
                if column not in columns:
                    continue
                try:
                    float(field.replace(decimal, ".") if decimal != "." else field)
                except ValueError:
                    return f"line {number:,}, column {column + 1} has a non-numeric value {field.strip()!r}"
    return None


def _csv_problem(message: str, names: list[str]) -> str:
    m = re.search(r"column #(\d+).*invalid value '([^']*)'", message)
    if m:
        return f"column {int(m.group(1)) + 1} has a non-numeric value {m.group(2)!r}"
    m = re.search(r"Expected (\d+) columns, got (\d+): (.*)", message)
    if m:
        return f"a line has {m.group(2)} values where {m.group(1)} were expected ({m.group(3)[:40]!r})"
    return f"unreadable text ({message.splitlines()[0] if message else 'parse error'})"
