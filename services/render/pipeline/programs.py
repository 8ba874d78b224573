"""Config -> resolved options -> shader variants (``#define`` sets), and a compiled-program cache.

Each technique that changes per-point or per-pixel code is a ``#define``, so a disabled
technique costs nothing on the GPU and switching one at runtime is one compile (cached after the
first time). :func:`all_variants` enumerates every program the pipeline can ask for, which is what
the shader tests compile.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import moderngl

import shaders
from protocol import config as cfgmod
from protocol.point_layout import SCHEME_LAYOUT

from .colors import LAYOUT_CODE, SCHEME_CODE, glsl_tables

POST_PASSES = ("fill", "ssao", "edl", "blur")
DEFAULT_POST_ORDER = ("fill", "ssao", "edl", "blur")


@dataclass(frozen=True)
class Options:
    """The pipeline's view of the config, parsed and defaulted.

    point_size_min_px / point_size_max_px are not here: the selection (services.lod.point_size)
    clamps and scales adaptive sizes, the pipeline draws them as given.
    """

    hidden_mesh: bool = True
    reverse_painter: bool = True
    single_pass_stereo: bool = False
    stereo_border_shrink: float = 0.5
    adaptive: bool = True
    point_size_px: float = 2.0
    round_points: bool = True
    paraboloids: bool = False
    edl: bool = True
    edl_strength: float = 1.0
    edl_radius: float = 1.4
    ssao: bool = False
    ssao_radius: float = 0.5
    ssao_samples: int = 12
    fill: bool = False
    fill_kernel: int = 5
    fill_threshold: float = 0.5
    fill_min_neighbors: int = 2
    blur: bool = False
    blur_radius: int = 1
    msaa: int = 0
    color_scheme: str = "rgb"
    # the elevation ramp's ends; None: the resident points' range (the config's NaN, kept out of
    # here because NaN != NaN would make every config snapshot new options, timed anew)
    elevation_min: float | None = None
    elevation_max: float | None = None
    upload_budget: int = 500_000
    point_path: str = "auto"  # the faster of "gl_points" and "compute" (the compute rasterizer), timed
    compute_depth_bits: int = 20  # the compute path's 32-bit words: depth bits, the rest colour
    overlay: bool = True  # measuring overlay: markers on picks, lines per measurement
    post_order: tuple[str, ...] = field(default=DEFAULT_POST_ORDER)

    @property
    def post_chain(self) -> tuple[str, ...]:
        return tuple(p for p in self.post_order if getattr(self, p))


def parse_post_order(value: Any) -> tuple[str, ...]:
    """``post_order``: comma list of fill/ssao/edl/blur; missing ones appended (a dict may name only some)."""
    if value is None:
        return DEFAULT_POST_ORDER
    items = [s.strip() for s in (value.split(",") if isinstance(value, str) else value) if s.strip()]
    bad = [s for s in items if s not in POST_PASSES]
    if bad or len(set(items)) != len(items):
        raise cfgmod.ConfigError(f"post_order expects a permutation of {', '.join(POST_PASSES)}, got {value!r}.")
    return tuple(items) + tuple(p for p in DEFAULT_POST_ORDER if p not in items)


def _finite_or_none(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def options_from(config: Mapping[str, Any]) -> Options:
    """Parse a (possibly partial) config dict against protocol.config; unknown keys are ignored."""
    c = cfgmod.defaults()
    c.update(cfgmod.validate({k: v for k, v in config.items() if k in cfgmod.BY_NAME}))
    return Options(
        hidden_mesh=c["hidden_mesh"],
        reverse_painter=c["reverse_painter"],
        single_pass_stereo=c["single_pass_stereo"],
        stereo_border_shrink=c["stereo_border_shrink"],
        adaptive=c["point_size"] == "adaptive",
        point_size_px=c["point_size_px"],
        round_points=c["round_points"],
        paraboloids=c["paraboloids"],
        edl=c["edl"],
        edl_strength=c["edl.strength"],
        edl_radius=c["edl.radius"],
        ssao=c["ssao"],
        ssao_radius=c["ssao.radius"],
        ssao_samples=c["ssao.samples"],
        fill=c["fill"],
        fill_kernel=c["fill.kernel"],
        fill_threshold=c["fill.depth_threshold"],
        fill_min_neighbors=c["fill.min_neighbors"],
        blur=c["blur"],
        blur_radius=c["blur.radius"],
        msaa=c["msaa"],
        color_scheme=c["color_scheme"],
        elevation_min=_finite_or_none(c["elevation.min"]),
        elevation_max=_finite_or_none(c["elevation.max"]),
        upload_budget=c["upload_budget"],
        post_order=parse_post_order(config.get("post_order")),
        point_path=c["point_path"],
        compute_depth_bits=c["compute.depth_bits"],
        overlay=parse_overlay(c.get("overlay", config.get("overlay"))),
    )


def parse_overlay(value: Any) -> bool:
    """``overlay`` (bool, default on) as a dict may hold it: a bool, 0 / 1, or on / off text."""
    if value is None:
        return True
    if isinstance(value, bool):
        return value
    if isinstance(value, (int, float)) and value in (0, 1):
        return bool(value)
    text = str(value).strip().lower()
    if text in ("1", "true", "on", "yes"):
        return True
    if text in ("0", "false", "off", "no"):
        return False
    raise cfgmod.ConfigError(f"overlay expects on or off, got {value!r}.")


def point_defines(
    color_scheme: str, adaptive: bool, round_points: bool, paraboloids: bool, single_pass_stereo: bool
) -> dict[str, Any]:
    layout = SCHEME_LAYOUT[color_scheme]
    return {
        "COLOR_SCHEME": SCHEME_CODE[color_scheme],
        "EXPECT_LAYOUT": LAYOUT_CODE[layout],
        "COLOR_TABLES": glsl_tables(),
        "ADAPTIVE_SIZE": adaptive,
        "ROUND_POINTS": round_points,
        "PARABOLOIDS": paraboloids,
        "SINGLE_PASS_STEREO": single_pass_stereo,
    }


def point_defines_for(o: Options) -> dict[str, Any]:
    return point_defines(o.color_scheme, o.adaptive, o.round_points, o.paraboloids, o.single_pass_stereo)


#: the extensions the compute rasterizer's one-word-per-pixel 64-bit atomics need
INT64_ATOMICS = ("GL_ARB_gpu_shader_int64", "GL_NV_shader_atomic_int64")


def word_bits_of(extensions) -> int:
    """64 where the driver offers 64-bit atomics on storage buffers (NVIDIA), else 32."""
    return 64 if all(e in extensions for e in INT64_ATOMICS) else 32


#: the compute rasterizer's resolve tile (pixels on a side): its points flag the tiles they touch and
#: the resolve draws only those. Smaller tiles skip more of a sparse image and cost the point pass
#: more flags and the resolve more vertices; 16 keeps both small at headset sizes.
RESOLVE_TILE = 16
#: the compute path draws nodes whose points are larger than this (px) with GL_POINTS, in the same
#: frame (after its resolve, depth-tested against it): on llvmpipe a compute splat costs about one
#: atomic per covered pixel, a GL point about the same at any size up to 12 px
GL_POINTS_ABOVE_PX = 6.0


def word_defines(word_bits: int, depth_bits: int) -> dict[str, Any]:
    """The compute rasterizer's word: 64-bit (depth bits, RGBA8) or 32-bit (``depth_bits`` of
    depth, the rest colour), and its resolve tile; shared by its point pass and its resolve."""
    return {"WORD_BITS": word_bits, "DEPTH_BITS": depth_bits if word_bits == 32 else False, "TILE": RESOLVE_TILE}


def compute_defines(
    color_scheme: str,
    adaptive: bool,
    round_points: bool,
    paraboloids: bool,
    word_bits: int = 32,
    depth_bits: int = 20,
    one_px: bool = False,
    positions_texture: bool = True,
    mark_tiles: bool = True,
) -> dict[str, Any]:
    """The compute rasterizer's one pass for a scheme, its point sizes and shape, and its word;
    ``one_px``: fixed 1 px squares (no splat loop, which llvmpipe would run masked for every point);
    ``positions_texture``: positions read through a buffer texture (the pool fits the driver's
    GL_MAX_TEXTURE_BUFFER_SIZE), else from the storage buffer; ``mark_tiles``: flag the resolve's
    tiles (for a tiled resolve)."""
    return {
        "COLOR_SCHEME": SCHEME_CODE[color_scheme],
        "EXPECT_LAYOUT": LAYOUT_CODE[SCHEME_LAYOUT[color_scheme]],
        "COLOR_TABLES": glsl_tables(),
        "ADAPTIVE_SIZE": adaptive,
        "ROUND_POINTS": round_points,
        "PARABOLOIDS": paraboloids,
        "ONE_PX": one_px and not (adaptive or round_points or paraboloids),
        "POSITIONS_TEXTURE": positions_texture,
        "MARK_TILES": mark_tiles,
        **word_defines(word_bits, depth_bits),
    }


def compute_defines_for(
    o: Options, word_bits: int, positions_texture: bool = True, mark_tiles: bool = True
) -> dict[str, Any]:
    one_px = not o.adaptive and o.point_size_px <= 1.0
    return compute_defines(
        o.color_scheme,
        o.adaptive,
        o.round_points,
        o.paraboloids,
        word_bits,
        o.compute_depth_bits,
        one_px,
        positions_texture,
        mark_tiles,
    )


#: post programs: variant name -> (file, defines)
POST_VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    "fill_x": ("fill", {"AXIS": "ivec2(1, 0)"}),
    "fill_y": ("fill", {"AXIS": "ivec2(0, 1)"}),
    "blur_x": ("blur", {"AXIS": "ivec2(1, 0)"}),
    "blur_y": ("blur", {"AXIS": "ivec2(0, 1)"}),
    "edl": ("edl", {}),
    "ssao": ("ssao", {}),
    "resolve": ("resolve", {}),
    "hidden_mesh": ("hidden_mesh", {}),
    "bare": ("bare", {}),
}


def all_variants() -> list[tuple[str, dict[str, Any]]]:
    """Every (file, defines) the pipeline can compile: all point variants and every post pass."""
    out = []
    for scheme in SCHEME_CODE:
        for flags in itertools.product((False, True), repeat=4):
            out.append(("points", point_defines(scheme, *flags)))
        shapes = itertools.product((False, True), repeat=3) if scheme == "rgb" else [(False,) * 3, (True,) * 3]
        out += [("points_compute", compute_defines(scheme, *flags)) for flags in shapes]
        out.append(("points_compute", compute_defines(scheme, False, False, False, one_px=True)))
        out.append(("points_compute", compute_defines(scheme, False, False, False, one_px=True, mark_tiles=False)))
    out += list(POST_VARIANTS.values())
    out += [
        ("resolve_compute", dict(word_defines(32, bits), TILED=tiled))
        for bits in cfgmod.BY_NAME["compute.depth_bits"].choices
        for tiled in (False, True)
    ]
    out += [("overlay", {"MARKER": True}), ("overlay", {}), ("labels", {})]
    return out


class ProgramCache:
    """Compiled programs by (file, defines); a recompiled variant is a dictionary hit next time."""

    def __init__(self, ctx: moderngl.Context):
        self.ctx = ctx
        self._progs: dict[tuple, moderngl.Program] = {}

    def get(self, name: str, defines: Mapping[str, Any] | None = None) -> moderngl.Program:
        key = (name, tuple(sorted((defines or {}).items())))
        prog = self._progs.get(key)
        if prog is None:
            stages = shaders.stages_of(name)
            src = {s: shaders.load(name, s, defines) for s in stages}
            if "compute" in src:
                prog = self.ctx.compute_shader(src["compute"])
            else:
                prog = self.ctx.program(vertex_shader=src["vertex"], fragment_shader=src.get("fragment"))
            self._progs[key] = prog
        return prog

    def post(self, variant: str) -> moderngl.Program:
        name, defines = POST_VARIANTS[variant]
        return self.get(name, defines)

    def __len__(self) -> int:
        return len(self._progs)
