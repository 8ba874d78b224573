"""Colour tables for every colour scheme, in one place, and their GLSL form.

The shaders never hard-code a colour: the tables here are turned into GLSL constant arrays
(:func:`glsl_tables`) and injected as a ``#define`` block, so the tests can check a rendered
pixel against the same table the shader was built from. ASPRS does not standardise colours, only
class codes (LAS 1.4 R15, classes 0-18); the colours below follow the common viewer convention
(ground brown, vegetation greens from low to high, buildings orange-red, water blue, ...).
"""

from __future__ import annotations

import numpy as np

#: ASPRS LAS 1.4 R15 standard classes 0-18 -> (name, sRGB 0..255)
ASPRS_CLASSES: tuple[tuple[str, tuple[int, int, int]], ...] = (
    ("created, never classified", (160, 160, 160)),  # 0
    ("unclassified", (200, 200, 200)),  # 1
    ("ground", (150, 100, 50)),  # 2 brown
    ("low vegetation", (140, 210, 90)),  # 3 light green
    ("medium vegetation", (60, 170, 40)),  # 4 green
    ("high vegetation", (20, 110, 20)),  # 5 dark green
    ("building", (230, 90, 40)),  # 6 orange-red
    ("low point (noise)", (255, 0, 255)),  # 7 magenta
    ("reserved", (120, 120, 120)),  # 8
    ("water", (30, 100, 230)),  # 9 blue
    ("rail", (110, 60, 130)),  # 10
    ("road surface", (80, 80, 80)),  # 11 asphalt
    ("reserved", (120, 120, 120)),  # 12
    ("wire - guard (shield)", (250, 230, 0)),  # 13
    ("wire - conductor (phase)", (250, 200, 0)),  # 14
    ("transmission tower", (200, 40, 40)),  # 15
    ("wire-structure connector", (250, 150, 0)),  # 16
    ("bridge deck", (170, 140, 110)),  # 17
    ("high noise", (255, 0, 160)),  # 18
)
#: the opaque clear colour behind the points (sRGB 0..255, alpha 255): a dark grey-blue night sky,
#: so an image read back or saved as PNG is never transparent (alpha 0 read as white by viewers)
BACKGROUND = (26, 30, 40)
#: the hidden-area mask's pixels (outside the lenses): black
MASK_COLOR = (0, 0, 0)
#: classes 19..255 (reserved / user definable) draw in this colour
OTHER_CLASS = (255, 255, 255)

#: return number 1..7 (index 0: return number 0 / invalid; >7 clamps to 7)
RETURN_COLORS: tuple[tuple[int, int, int], ...] = (
    (128, 128, 128),
    (230, 50, 50),
    (50, 200, 50),
    (50, 90, 230),
    (230, 200, 40),
    (200, 60, 200),
    (40, 200, 200),
    (255, 255, 255),
)

#: elevation ramp stops, evenly spaced from elevation.min (t=0) to elevation.max (t=1)
ELEVATION_RAMP: tuple[tuple[int, int, int], ...] = (
    (40, 30, 140),
    (30, 130, 200),
    (60, 190, 90),
    (240, 220, 60),
    (200, 40, 30),
)

#: node depth (LoD level) -> colour, level modulo the table length
LEVEL_COLORS: tuple[tuple[int, int, int], ...] = (
    (230, 25, 75),
    (60, 180, 75),
    (255, 225, 25),
    (0, 130, 200),
    (245, 130, 48),
    (145, 30, 180),
    (70, 240, 240),
    (240, 50, 230),
)

#: a node whose resident attribute does not match the active scheme yet (re-upload pending)
MISMATCH = (96, 96, 96)

#: layout name -> code stored per node (the shader checks it against the scheme's layout)
LAYOUT_CODE = {"none": 0, "rgba8": 1, "u8": 2, "u16": 3, "u8x2": 4}
SCHEME_CODE = {"rgb": 0, "classification": 1, "intensity": 2, "elevation": 3, "return_number": 4, "level": 5}


def classification_color(cls: int) -> tuple[int, int, int]:
    return ASPRS_CLASSES[cls][1] if 0 <= cls < len(ASPRS_CLASSES) else OTHER_CLASS


def intensity_color(value: int) -> tuple[int, int, int]:
    g = round(value / 65535.0 * 255.0)
    return (g, g, g)


def return_color(return_number: int) -> tuple[int, int, int]:
    return RETURN_COLORS[min(max(return_number, 0), len(RETURN_COLORS) - 1)]


def level_color(level: int) -> tuple[int, int, int]:
    return LEVEL_COLORS[level % len(LEVEL_COLORS)]


def elevation_color(t: float) -> tuple[int, int, int]:
    ramp = np.asarray(ELEVATION_RAMP, dtype=np.float64)
    x = min(max(t, 0.0), 1.0) * (len(ramp) - 1)
    i = min(int(x), len(ramp) - 2)
    c = ramp[i] * (1 - (x - i)) + ramp[i + 1] * (x - i)
    return tuple(int(round(v)) for v in c)


def _vec3_array(name: str, colors) -> str:
    items = ",".join("vec3(%.6f,%.6f,%.6f)" % tuple(v / 255.0 for v in c) for c in colors)
    return f"const vec3 {name}[{len(colors)}] = vec3[{len(colors)}]({items});"


def glsl_tables() -> str:
    """GLSL constant arrays of every table (one line each), for the point shader."""
    lines = [
        _vec3_array("CLASS_COLORS", [c for _, c in ASPRS_CLASSES] + [OTHER_CLASS]),
        _vec3_array("RETURN_COLORS", RETURN_COLORS),
        _vec3_array("ELEVATION_RAMP", ELEVATION_RAMP),
        _vec3_array("LEVEL_COLORS", LEVEL_COLORS),
        "const vec3 MISMATCH_COLOR = vec3(%.6f,%.6f,%.6f);" % tuple(v / 255.0 for v in MISMATCH),
    ]
    return " ".join(lines)
