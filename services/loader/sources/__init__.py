"""Input formats for `pcvr build`: each turns a file into a :class:`PointSource` of raw records.

:func:`open_source` picks the reader from the file's content and extension.
"""

from __future__ import annotations

from .base import Attribute, PointSource, SourceError, SourceInfo, require_file

__all__ = ["FORMATS", "Attribute", "PointSource", "SourceError", "SourceInfo", "open_source"]

#: extension -> (module, class); the readers helper adds PLY, XYZ/TXT/CSV and E57.
FORMATS: dict[str, tuple[str, str]] = {
    ".las": ("las", "LasSource"),
    ".laz": ("las", "LasSource"),
    ".ply": ("ply", "PlySource"),
    ".xyz": ("text", "TextSource"),
    ".txt": ("text", "TextSource"),
    ".csv": ("text", "TextSource"),
    ".pts": ("text", "TextSource"),
    ".e57": ("e57", "E57Source"),
}


def open_source(path: str, **options) -> PointSource:
    import importlib

    p = require_file(path)
    name = p.name.lower()
    ext = ".copc.laz" if name.endswith(".copc.laz") else p.suffix.lower()
    ext = ".laz" if ext == ".copc.laz" else ext
    with open(p, "rb") as fh:
        magic = fh.read(4)
    if magic == b"LASF":
        ext = ".las"
    if ext not in FORMATS:
        raise SourceError(
            f"{p}: unknown point cloud format {p.suffix or '(no extension)'!r} "
            f"(pcvr reads {', '.join(sorted(FORMATS))})."
        )
    module, cls = FORMATS[ext]
    mod = importlib.import_module(f"{__name__}.{module}")
    return getattr(mod, cls)(str(p), **options) if options else getattr(mod, cls)(str(p))
