"""The g-buffer and the post-processing targets, allocated only for what the enabled passes read.

Both eyes share one double-width image (left half eye 0): single-pass stereo needs it, and the
two-pass path then differs only in its viewport/scissor, so every later pass runs once for both
eyes. A mono view (the desktop's) has an image one eye wide: no pass touches a second half. Always: colour (RGBA8, opaque: the background is colors.BACKGROUND, told apart by depth 0)
and float depth (reverse-Z, 32F). MSAA adds multisampled colour+depth for the point pass,
resolved into the g-buffer. The compute point path (``point_path`` compute or auto) adds one
word per pixel (depth and colour, 4 or 8 bytes), resolved into the g-buffer the same way, and a flag
per :data:`~.programs.RESOLVE_TILE`-pixel square tile that a point touched (a tiled resolve draws
only those: :mod:`.resolve_choice`). Any post pass adds two
ping-pong colour targets; hole filling (the one pass that rewrites depth) adds two R32F depth
targets. Each eye's final image gets its own texture for submission to the HMD.
"""

from __future__ import annotations

from dataclasses import dataclass

import moderngl

from .gl import depth32f
from .programs import RESOLVE_TILE, Options


@dataclass(frozen=True)
class GpuTarget:
    """One GPU allocation of the g-buffer: which target it is and its bytes."""

    name: str
    nbytes: int


def _texture(name: str, tex: moderngl.Texture, depth: bool = False) -> GpuTarget:
    """Bytes of a texture as specified: depth textures are DEPTH_COMPONENT32F (:func:`gl.depth32f`)."""
    w, h = tex.size
    texel = 4 if depth else tex.components * int(tex.dtype[1:])
    return GpuTarget(name, w * h * texel * max(tex.samples, 1))


def _nearest(tex: moderngl.Texture) -> moderngl.Texture:
    tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
    tex.repeat_x = tex.repeat_y = False
    return tex


class GBuffer:
    def __init__(
        self, ctx: moderngl.Context, eye_size: tuple[int, int], opts: Options, eyes: int = 2, word_bits: int = 32
    ):
        self.ctx = ctx
        self.eye_size = (int(eye_size[0]), int(eye_size[1]))
        self.eyes = int(eyes)
        w, h = self.eye_size
        self.size = (self.eyes * w, h)
        self.msaa = opts.msaa
        self.has_post = bool(opts.post_chain)
        self.has_fill_depth = opts.fill
        self._owned: list = []
        self.color = self._tex(ctx.texture(self.size, 4))
        self.depth = self._depth(depth32f(ctx, self.size))
        self.fbo = self._own(ctx.framebuffer([self.color], self.depth))
        self.ms_fbo = None
        if self.msaa:
            self.ms_color = self._own(ctx.texture(self.size, 4, samples=self.msaa))  # no sampler state
            self.ms_depth = self._depth(depth32f(ctx, self.size, samples=self.msaa), multisample=True)
            self.ms_fbo = self._own(ctx.framebuffer([self.ms_color], self.ms_depth))
        self.ping: list[moderngl.Texture] = []
        self.ping_depth: list[moderngl.Texture] = []
        if self.has_post:
            self.ping = [self._tex(ctx.texture(self.size, 4)) for _ in range(2)]
        if self.has_fill_depth:
            self.ping_depth = [self._tex(ctx.texture(self.size, 1, dtype="f4")) for _ in range(2)]
        self.word_bytes = word_bits // 8 if opts.point_path != "gl_points" else 0
        self.cs_words = self.cs_tiles = None
        #: tiles per row and column of the double-width image (the last ones may be partial)
        self.tiles = tuple(-(-n // RESOLVE_TILE) for n in self.size)
        if self.word_bytes:  # the compute rasterizer's (depth, colour) word per pixel, a flag per tile
            px = self.size[0] * self.size[1]
            self.cs_words = self._own(ctx.buffer(bytes(px * self.word_bytes)))  # zeros; resolve keeps it cleared
            self.cs_tiles = self._own(ctx.buffer(bytes(self.tiles[0] * self.tiles[1] * 4)))
        self.eye_color = [self._tex(ctx.texture(self.eye_size, 4)) for _ in range(self.eyes)]
        self.eye_fbo = [self._own(ctx.framebuffer([t])) for t in self.eye_color]
        self._fbos: dict[tuple, moderngl.Framebuffer] = {}

    def matches(self, eye_size, opts: Options, eyes: int = 2, word_bits: int = 32) -> bool:
        return (
            tuple(eye_size) == self.eye_size
            and eyes == self.eyes
            and opts.msaa == self.msaa
            and bool(opts.post_chain) == self.has_post
            and opts.fill == self.has_fill_depth
            and (word_bits // 8 if opts.point_path != "gl_points" else 0) == self.word_bytes
        )

    def point_target(self, path: str) -> moderngl.Framebuffer:
        """Where the mask (and GL_POINTS) draws for the point path of this frame."""
        if path == "compute":
            return self.fbo  # the mask goes straight into the g-buffer, the words resolve onto it
        return self.ms_fbo if self.ms_fbo is not None else self.fbo

    def target(self, color: moderngl.Texture, depth: moderngl.Texture | None = None) -> moderngl.Framebuffer:
        """A framebuffer writing ``color`` (and an R32F ``depth`` colour target), cached."""
        key = (color.glo, depth.glo if depth is not None else 0)
        fbo = self._fbos.get(key)
        if fbo is None:
            fbo = self._fbos[key] = self._own(self.ctx.framebuffer([color] + ([depth] if depth is not None else [])))
        return fbo

    def targets(self) -> list[GpuTarget]:
        """Every image and buffer this g-buffer holds, named, with its bytes as allocated (so a
        benchmark or a test sees what a combination of passes costs on the GPU)."""
        out = [_texture("color", self.color), _texture("depth", self.depth, depth=True)]
        if self.ms_fbo is not None:
            out += [_texture("ms_color", self.ms_color), _texture("ms_depth", self.ms_depth, depth=True)]
        out += [_texture(f"ping[{i}]", t) for i, t in enumerate(self.ping)]
        out += [_texture(f"ping_depth[{i}]", t) for i, t in enumerate(self.ping_depth)]
        if self.cs_words is not None:
            out += [GpuTarget("cs_words", self.cs_words.size), GpuTarget("cs_tiles", self.cs_tiles.size)]
        out += [_texture(f"eye_color[{i}]", t) for i, t in enumerate(self.eye_color)]
        return out

    def nbytes(self) -> int:
        return sum(t.nbytes for t in self.targets())

    def _own(self, obj):
        self._owned.append(obj)
        return obj

    def _tex(self, tex):
        return self._own(_nearest(tex))

    def _depth(self, tex, multisample: bool = False):
        if not multisample:  # sampler state is invalid on multisample textures
            _nearest(tex)
            tex.compare_func = ""  # sample raw depth, not a shadow comparison
        return self._own(tex)

    def release(self) -> None:
        for obj in reversed(self._owned):
            obj.release()
        self._owned.clear()
        self._fbos.clear()
