"""GLSL sources, one program per file, assembled per variant with injected ``#define``s.

Each ``*.glsl`` file holds every stage of one program, split by ``#if defined VERTEX_SHADER`` /
``FRAGMENT_SHADER`` / ``COMPUTE_SHADER``; ``#include "other.glsl"`` pulls a shared snippet in
(once per include site). Keeping the stages together makes a variant's interface (in/out
varyings, uniforms) readable in one place, and switching techniques by ``#define`` lets the
pipeline compile exactly the code an enabled technique needs instead of branching per fragment.
The sources ship as package data and are read through :mod:`importlib.resources`, so they work
from a wheel as well as from the checkout.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from functools import cache
from importlib import resources

GLSL_VERSION = "#version 450 core"
STAGES = ("vertex", "fragment", "compute")
_STAGE_MACRO = {"vertex": "VERTEX_SHADER", "fragment": "FRAGMENT_SHADER", "compute": "COMPUTE_SHADER"}
_INCLUDE = re.compile(r'^\s*#\s*include\s+"([^"]+)"\s*$', re.M)
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


class ShaderSourceError(ValueError):
    """A missing program file, an unknown stage or a malformed define (one sentence)."""


def available() -> list[str]:
    """Names of the programs shipped in this package (file stems; ``_*.glsl`` are include snippets)."""
    return sorted(
        p.name[:-5]
        for p in resources.files(__name__).iterdir()
        if p.name.endswith(".glsl") and not p.name.startswith("_")
    )


@cache
def _read(filename: str) -> str:
    path = resources.files(__name__) / filename
    if not path.is_file():
        raise ShaderSourceError(f"no shader file {filename!r} in the shaders package.")
    return path.read_text(encoding="utf-8")


def _expand(filename: str, depth: int = 0) -> str:
    if depth > 8:
        raise ShaderSourceError(f"#include nesting too deep at {filename!r}.")
    text = _read(filename)

    def sub(m: re.Match) -> str:
        return _expand(m.group(1), depth + 1) + "\n"

    return _INCLUDE.sub(sub, text)


def _define_lines(defines: Mapping[str, object] | None) -> list[str]:
    out = []
    for name in sorted(defines or {}):
        value = (defines or {})[name]
        if not _NAME.match(name):
            raise ShaderSourceError(f"define name {name!r} is not a GLSL identifier.")
        if value is None or value is False:
            continue
        if value is True:
            value = 1
        text = str(value)
        if "\n" in text:
            raise ShaderSourceError(f"define {name} spans several lines.")
        out.append(f"#define {name} {text}")
    return out


def load(name: str, stage: str, defines: Mapping[str, object] | None = None) -> str:
    """Source of stage ``stage`` of program ``name`` with ``defines`` injected after ``#version``.

    ``defines`` values: True/1 define the macro as 1, False/None leave it undefined, anything
    else is written verbatim (numbers, GLSL expressions on one line).
    """
    if stage not in _STAGE_MACRO:
        raise ShaderSourceError(f"unknown shader stage {stage!r} (one of {', '.join(STAGES)}).")
    body = _expand(name if name.endswith(".glsl") else name + ".glsl")
    head = [GLSL_VERSION, f"#define {_STAGE_MACRO[stage]} 1", *_define_lines(defines), "#line 1"]
    return "\n".join(head) + "\n" + body


def stages_of(name: str) -> tuple[str, ...]:
    """Which stages a program file defines (by the stage macros it tests)."""
    body = _expand(name if name.endswith(".glsl") else name + ".glsl")
    return tuple(s for s in STAGES if _STAGE_MACRO[s] in body)
