"""Runtime configuration: every technique and parameter a user can switch while pcvr runs.

One flat namespace of dotted keys (``fill.kernel``), each with a type, a default, a range or a
set of choices, and a sentence of help. The launcher's socket API validates ``config set`` here,
the render pipeline compiles shader variants from it, lod reads the budget keys. Keeping it in
``protocol`` means every process agrees on names and defaults without importing each other.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any


class ConfigError(ValueError):
    """An unknown key or a value outside what the key accepts (one sentence)."""


@dataclass(frozen=True)
class Key:
    name: str
    kind: type  # bool, int, float or str
    default: Any
    help: str
    choices: tuple[Any, ...] = ()
    lo: float | None = None
    hi: float | None = None

    def parse(self, value: Any) -> Any:
        """Accept the typed value or its text form (from the command line or JSON)."""
        try:
            if self.kind is bool:
                if isinstance(value, str):
                    low = value.strip().lower()
                    if low in ("1", "true", "on", "yes"):
                        return True
                    if low in ("0", "false", "off", "no"):
                        return False
                    raise ValueError
                if isinstance(value, (bool, int)) and value in (0, 1):
                    return bool(value)
                raise ValueError
            if self.kind is int:
                if isinstance(value, bool):
                    raise ValueError
                if isinstance(value, float) and not value.is_integer():
                    raise ValueError
                v = int(value)
            elif self.kind is float:
                if isinstance(value, bool):
                    raise ValueError
                v = float(value)
                if v != v or v in (float("inf"), float("-inf")):
                    raise ValueError
            else:
                v = str(value)
        except (TypeError, ValueError):
            raise ConfigError(f"config key {self.name!r} expects {self._expects()}, got {value!r}.") from None
        if self.choices and v not in self.choices:
            raise ConfigError(f"config key {self.name!r} expects {self._expects()}, got {value!r}.")
        if (self.lo is not None and v < self.lo) or (self.hi is not None and v > self.hi):
            raise ConfigError(f"config key {self.name!r} expects {self._expects()}, got {value!r}.")
        return v

    def _expects(self) -> str:
        if self.kind is bool:
            return "on or off"
        if self.choices:
            return "one of " + ", ".join(str(c) for c in self.choices)
        rng = ""
        if self.lo is not None or self.hi is not None:
            rng = f" in [{self.lo if self.lo is not None else '-inf'}, {self.hi if self.hi is not None else 'inf'}]"
        return f"{'an integer' if self.kind is int else 'a number' if self.kind is float else 'text'}{rng}"


COLOR_SCHEMES = ("rgb", "classification", "intensity", "elevation", "return_number", "level")

KEYS: tuple[Key, ...] = (
    # performance techniques (paper section 4)
    Key("hidden_mesh", bool, True, "mask each eye's invisible lens area before the point pass (early depth rejection)"),
    Key("reverse_painter", bool, True, "draw selected nodes front to back so early-z rejects occluded fragments"),
    Key("single_pass_stereo", bool, False, "draw both eyes in one instanced pass into a double-width target"),
    Key(
        "stereo_border_shrink",
        float,
        0.5,
        "single-pass stereo: fraction of the point size kept at the middle border",
        lo=0.0,
        hi=1.0,
    ),
    # point appearance (paper section 5.1, 5.2)
    Key(
        "point_size",
        str,
        "adaptive",
        "fixed pixel size, or adaptive per node from its box and spacing",
        choices=("fixed", "adaptive"),
    ),
    Key(
        "point_size_px",
        float,
        2.0,
        "point diameter in pixels (fixed), or the scale applied to adaptive sizes",
        lo=0.5,
        hi=64.0,
    ),
    Key("point_size_min_px", float, 1.0, "smallest adaptive point size in pixels", lo=0.5, hi=64.0),
    Key("point_size_max_px", float, 12.0, "largest adaptive point size in pixels", lo=0.5, hi=128.0),
    Key(
        "point_path",
        str,
        "auto",
        "how points are rasterized: gl_points (multi-draw GL_POINTS), compute (a compute-shader "
        "rasterizer: one atomic pass, no msaa), or auto (render times both on its first frames "
        "and keeps the faster)",
        choices=("gl_points", "compute", "auto"),
    ),
    Key(
        "compute.depth_bits",
        int,
        20,
        "compute point path without 64-bit atomics: depth bits of its 32-bit word, the rest colour",
        choices=(12, 14, 16, 18, 20, 22),
    ),
    Key("round_points", bool, True, "discard fragments outside the point's disk (round splats)"),
    Key(
        "paraboloids", bool, False, "offset each fragment's depth as a paraboloid towards the viewer (disables early-z)"
    ),
    # post-processing (paper section 5.3, 5.4)
    Key("edl", bool, True, "eye-dome lighting: darken depth discontinuities to show silhouettes"),
    Key("edl.strength", float, 1.0, "eye-dome lighting response", lo=0.0, hi=10.0),
    Key("edl.radius", float, 1.4, "eye-dome lighting sample radius in pixels", lo=0.5, hi=8.0),
    Key("ssao", bool, False, "screen-space ambient occlusion"),
    Key("ssao.radius", float, 0.5, "SSAO sample radius in metres", lo=0.01, hi=50.0),
    Key("ssao.samples", int, 12, "SSAO samples per pixel", lo=4, hi=64),
    Key("fill", bool, False, "fill holes between points with two separable depth-aware kernels"),
    Key("fill.kernel", int, 5, "hole-filling kernel width in pixels (odd)", choices=(3, 5, 7, 9)),
    Key("fill.depth_threshold", float, 0.5, "relative depth difference that marks a pixel as a hole", lo=0.0, hi=10.0),
    Key("fill.min_neighbors", int, 2, "neighbours closer than the pixel needed to fill it", lo=1, hi=8),
    Key("blur", bool, False, "blur colours to harmonise z-fighting and aliasing"),
    Key("blur.radius", int, 1, "blur kernel radius in pixels", lo=1, hi=4),
    Key("overlay", bool, True, "draw the measuring overlay: a marker on every picked point, a line per measurement"),
    Key(
        "hud",
        bool,
        True,
        "desktop views: draw the heads-up display (frame rate, points drawn, budget, colour scheme, CRS unit)",
    ),
    Key(
        "post_order",
        str,
        "fill,ssao,edl,blur",
        "order of the post passes: fill, ssao, edl, blur in any order (unnamed ones follow in that order)",
    ),
    Key("msaa", int, 0, "multisample count for the point pass, 0 = off", choices=(0, 2, 4, 8)),
    # colour
    Key("color_scheme", str, "rgb", "what colours the points", choices=COLOR_SCHEMES),
    Key("elevation.min", float, float("nan"), "elevation ramp bottom in world units (NaN = the cloud's minimum)"),
    Key("elevation.max", float, float("nan"), "elevation ramp top in world units (NaN = the cloud's maximum)"),
    # budget (paper section 3.1)
    Key("budget", int, 3_000_000, "points drawn per frame, shared by every cloud", lo=1_000, hi=500_000_000),
    Key("dynamic_budget", bool, True, "adjust the budget from measured frame times to hold target_fps"),
    Key(
        "target_fps",
        float,
        90.0,
        "frame rate the dynamic budget holds: on a vsync (90, 45, 30 fps at 90 Hz) nine in ten frames on time, between vsyncs the median frame on it",
        lo=1.0,
        hi=240.0,
    ),
    Key(
        "min_node_px",
        float,
        8.0,
        "nodes projecting smaller than this many pixels are not drawn (detail culling)",
        lo=0.0,
        hi=1000.0,
    ),
    Key("upload_budget", int, 500_000, "points uploaded to the GPU per frame at most", lo=1_000, hi=100_000_000),
    Key(
        "gpu_memory_points",
        int,
        20_000_000,
        "points resident on the GPU at most (the pool is allocated when render starts: a larger value applies at its next start)",
        lo=10_000,
        hi=2_000_000_000,
    ),
)

# NaN defaults compare unequal to themselves; elevation.* parse accepts NaN explicitly.
_NAN_OK = {"elevation.min", "elevation.max"}

BY_NAME: dict[str, Key] = {k.name: k for k in KEYS}


def defaults() -> dict[str, Any]:
    return {k.name: k.default for k in KEYS}


POST_PASSES = ("fill", "ssao", "edl", "blur")


def parse_value(name: str, value: Any) -> Any:
    key = BY_NAME.get(name)
    if key is None:
        raise ConfigError(f"unknown config key {name!r} (known: {', '.join(sorted(BY_NAME))}).")
    if name in _NAN_OK and (value is None or str(value).strip().lower() == "nan"):
        return float("nan")
    v = key.parse(value)
    if name == "post_order":
        passes = [p.strip() for p in v.split(",") if p.strip()]
        if len(set(passes)) != len(passes) or not set(passes) <= set(POST_PASSES):
            raise ConfigError(
                f"config key 'post_order' expects a permutation of {', '.join(POST_PASSES)}, got {value!r}."
            )
        v = ",".join(passes + [p for p in POST_PASSES if p not in passes])  # unnamed passes keep their place after
    return v


def validate(changes: Mapping[str, Any]) -> dict[str, Any]:
    """Parse every entry of ``changes``; raises ConfigError on the first bad one."""
    return {name: parse_value(name, value) for name, value in changes.items()}


def techniques_off(**changes: Any) -> dict[str, Any]:
    """Every technique of the pipeline off, fixed 2 px square points, RGB: the baseline that the
    benchmarks and the image tests change one key at a time from (``changes`` on top)."""
    base = dict(
        hidden_mesh=False,
        reverse_painter=False,
        single_pass_stereo=False,
        point_size="fixed",
        point_size_px=2.0,
        round_points=False,
        paraboloids=False,
        edl=False,
        ssao=False,
        fill=False,
        blur=False,
        msaa=0,
        color_scheme="rgb",
        point_path="gl_points",
    )
    return {**base, **changes}


def validate_known(values: Mapping[str, Any]) -> dict[str, Any]:
    """:func:`validate` over the keys this version knows: a newer peer's config snapshot may hold
    more (the protocol's tolerance), and an older file may still name a removed key."""
    return validate({name: value for name, value in values.items() if name in BY_NAME})


def merged(base: Mapping[str, Any], changes: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    out.update(validate(changes))
    return out
