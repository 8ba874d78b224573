"""Byte sizes as users write them on the command line (680M, 2G, 1.5G, 4096)."""
from __future__ import annotations

from services.errors import UserError

_MULT = {"K": 2**10, "M": 2**20, "G": 2**30, "T": 2**40}


def parse_size(text: str | int, option: str = "size") -> int:
    """Bytes from ``text``; a bad value is a UserError naming ``option`` (e.g. ``--memory-limit``)."""
    if isinstance(text, int):
        return text
    t = str(text).strip().upper().rstrip("B")
    try:
        if t and t[-1] in _MULT:
            return int(float(t[:-1]) * _MULT[t[-1]])
        return int(float(t))
    except ValueError:
        raise UserError(f"{option} {text!r} is not a size (expected e.g. 680M or 2G).") from None
