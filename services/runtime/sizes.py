"""Sizes and counts as users write them on the command line (680M, 2G bytes; 10M, 2.5e7 points)."""

from __future__ import annotations

from services.runtime.errors import UserError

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


def parse_count(text: str) -> int:
    """'10M', '2.5e7', '1_000' -> int (decimal multipliers); ValueError otherwise, which argparse
    turns into a one-line usage error when this is an option's ``type``."""
    t = str(text).strip().replace("_", "").upper()
    mult = {"K": 10**3, "M": 10**6, "G": 10**9}.get(t[-1:], 1)
    value = float(t[:-1] if mult > 1 else t) * mult
    if value != int(value):
        raise ValueError(text)
    return int(value)


parse_count.__name__ = "count"  # argparse says "invalid count value: ..."
