"""Head path files: the poses of a recorded or scripted flight, read where the file is.

A head path is rows ``t, x, y, z, yaw, pitch`` (seconds, scene units, degrees), from a JSON list
of ``{"t", "position", "yaw", "pitch"}`` or a CSV file (``t,x,y,z,yaw,pitch``, ``#`` comments and a
header line starting with ``t`` skipped). Why in protocol: the file is read by whoever has it, the
user's client or the render service at start, and its rows travel in ``path_play.keys``, so a
request never names a file on the machine that serves it.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

#: the head paths every simulated head knows by name
BUILTIN = ("overview", "orbit", "flyover")
COLUMNS = ("t", "x", "y", "z", "yaw", "pitch")
MAX_ROWS = 100_000


def check_rows(rows, where: str = "the head path") -> list[list[float]]:
    """``rows`` as lists of six finite floats, or ValueError naming the first bad row."""
    if not isinstance(rows, (list, tuple)) or not rows:
        raise ValueError(f"{where} has no poses (rows of {', '.join(COLUMNS)}).")
    if len(rows) > MAX_ROWS:
        raise ValueError(f"{where} has {len(rows)} poses, more than {MAX_ROWS}.")
    out = []
    for i, r in enumerate(rows):
        if (
            not isinstance(r, (list, tuple))
            or len(r) != len(COLUMNS)
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in r)
        ):
            raise ValueError(f"{where}: pose {i} is not six finite numbers ({', '.join(COLUMNS)}).")
        out.append([float(v) for v in r])
    return out


def read_rows(path: str | Path) -> list[list[float]]:
    """The poses of a JSON or CSV head path file, or ValueError naming the file and the problem."""
    p = Path(path)
    rows = []
    try:
        if p.suffix.lower() == ".json":
            for r in json.loads(p.read_text()):
                rows.append(
                    [float(r["t"]), *map(float, r["position"]), float(r.get("yaw", 0)), float(r.get("pitch", 0))]
                )
        else:
            with p.open() as f:
                for r in csv.reader(f):
                    if r and not r[0].strip().startswith(("#", "t")):
                        rows.append([float(v) for v in r[:6]])
    except OSError as exc:
        raise ValueError(f"cannot read the head path {p} ({exc.strerror or exc}).") from None
    except (ValueError, TypeError, KeyError, AttributeError) as exc:
        raise ValueError(f"{p} is not a head path ({exc.__class__.__name__}: {exc}).") from None
    return check_rows(rows, str(p))
