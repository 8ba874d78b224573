"""Scene set-up done once per run by the launcher: datasets, their placement, the shared pool size.

Placement: every cloud keeps its float64 world coordinates on disk and in the loader; a per-cloud
float64 *model* matrix maps them into one scene frame (z up). The default arrangement puts the
first cloud's box centre at the scene origin with its lowest point at z = 0 and the others side by
side along x, so two clouds from different continents (Oregon feet, Swiss metres) are both in view.

Pool size: slots are as large as the largest node of any cloud in the widest layout, and as many
as the memory budget allows; all clouds share them (one budget, paper section 3.1).
"""

from __future__ import annotations

import hashlib
import logging
import os
from pathlib import Path

import numpy as np

from protocol.dataset import DatasetError, open_dataset
from protocol.shm import PoolSpec
from protocol.storage import is_url
from services.runtime.errors import UserError

log = logging.getLogger("launcher")

RAW_SUFFIXES = (".las", ".laz", ".ply", ".e57", ".xyz", ".txt", ".csv", ".pts")


def cache_dir() -> Path:
    base = os.environ.get("PCVR_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "pcvr"
    )
    p = Path(base)
    p.mkdir(parents=True, exist_ok=True)
    return p


def ensure_dataset(path: str, quiet: bool = True) -> str:
    """A built dataset directory (or URL) for ``path``: itself, or a cached build of a raw point file."""
    if is_url(path):
        return path
    p = Path(path)
    if p.is_dir():
        return str(p)
    if not p.is_file():
        raise UserError(f"{path} does not exist.")
    if p.suffix.lower() not in RAW_SUFFIXES:
        raise UserError(f"{path} is neither a pcvr dataset directory nor a point file ({', '.join(RAW_SUFFIXES)}).")
    st = p.stat()
    tag = hashlib.sha1(f"{p.resolve()}:{st.st_size}:{st.st_mtime_ns}".encode()).hexdigest()[:10]
    out = cache_dir() / f"{p.stem}-{tag}.pcvr"
    if not (out / "meta.json").is_file():
        from services.loader.build import build_dataset

        log.info("building %s -> %s (once; cached)", p.name, out)
        build_dataset([str(p)], str(out), force=True, quiet=quiet)
    return str(out)


def arrange(paths: list[str], gap: float = 0.1) -> dict:
    """Model matrices (16 float64, row-major) per cloud and the scene box."""
    models, lo_all, hi_all = [], [], []
    x_cursor = 0.0
    for i, path in enumerate(paths):
        try:
            with open_dataset(path) as ds:
                lo, hi = np.asarray(ds.meta.bbox_min, np.float64), np.asarray(ds.meta.bbox_max, np.float64)
        except DatasetError as exc:
            raise UserError(str(exc)) from None
        except (ValueError, KeyError, TypeError, OSError) as exc:  # a damaged meta.json, an unreadable file
            raise UserError(
                f"{path} is not a readable pcvr dataset ({exc.__class__.__name__}: "
                f"{str(exc).rstrip('.')}); rebuild it with `pcvr build`."
            ) from None
        size = hi - lo
        centre = (lo + hi) / 2
        m = np.eye(4)
        if i == 0:
            m[:3, 3] = [-centre[0], -centre[1], -lo[2]]
            x_cursor = size[0] / 2
        else:
            x_cursor += gap * size[0] + size[0] / 2
            m[:3, 3] = [x_cursor - centre[0], -centre[1], -lo[2]]
            x_cursor += size[0] / 2
        models.append(m.ravel().tolist())
        lo_all.append(lo + m[:3, 3])
        hi_all.append(hi + m[:3, 3])
    return {"models": models, "bbox_min": np.min(lo_all, 0).tolist(), "bbox_max": np.max(hi_all, 0).tolist()}


def pool_spec(paths: list[str], prefix: str, memory: int) -> PoolSpec:
    biggest = 1
    for path in paths:
        with open_dataset(path) as ds:
            biggest = max(biggest, int(ds.nodes.own_count.max()))
    spec = PoolSpec.for_budget(prefix + "pool", memory, biggest)
    return spec
