"""Measurement labels: each measurement's distance as text beside its line, in both eyes.

A surveyor reads the number where the line is, not in a desktop panel. Text is laid out once per
change on the CPU from a glyph atlas rendered by Pillow's built-in FreeType font (no font file to
ship or find), as pixel quads relative to an anchor; per frame each eye projects the
measurement's midpoint in float64 (the overlay's rule: no UTM-sized number reaches the GPU) and
the quads are shifted there, so the label sits at the midpoint's depth in the stereo pair (each
eye gets its own disparity). A dark backdrop keeps the text legible over any colour scheme; no
depth test: a label is read, not occluded. The program compiles on the first label (an overlay
without measurements never builds the atlas).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import lru_cache

import moderngl
import numpy as np

from .passes import set_uniform

CHARS = "".join(chr(c) for c in range(32, 127))
TEXT_COLOR = (1.0, 1.0, 1.0, 1.0)
BACKDROP_COLOR = (0.08, 0.08, 0.08, 0.78)
PAD_PX = 2  # backdrop margin around the text
LIFT_PX = 6  # gap between the midpoint and the label's lower edge
_FLOATS = 8  # px, py, u, v, r, g, b, a


def font_px(eye_height: int) -> int:
    """Text height for an eye image: ~1/28 of its height (a readable size in a headset), 10..48 px."""
    return int(min(48, max(10, round(eye_height / 28))))


class GlyphAtlas:
    """Printable ASCII in cells of one line height; ``advance`` per character in pixels."""

    def __init__(self, px: int):
        from PIL import Image, ImageDraw, ImageFont

        font = ImageFont.load_default(size=px)
        ascent, descent = font.getmetrics() if hasattr(font, "getmetrics") else (px, px // 4)
        self.line_h = int(ascent + descent)
        self.advance = {c: float(font.getlength(c)) for c in CHARS}
        self.cell_w = int(math.ceil(max(self.advance.values()))) + 2
        cols = 16
        rows = -(-len(CHARS) // cols)
        img = Image.new("L", (cols * self.cell_w, rows * self.line_h), 0)
        draw = ImageDraw.Draw(img)
        self.origin = {}
        for i, c in enumerate(CHARS):
            x, y = (i % cols) * self.cell_w, (i // cols) * self.line_h
            draw.text((x + 1, y), c, font=font, fill=255)
            self.origin[c] = (x, y)
        self.image = np.asarray(img, np.uint8)

    def width(self, text: str) -> float:
        return sum(self.advance.get(c, self.advance["?"]) for c in text)


@lru_cache(maxsize=4)
def atlas_for(px: int) -> GlyphAtlas:
    return GlyphAtlas(px)


def _quad(x0, y0, x1, y1, u0, v0, u1, v1, rgba) -> np.ndarray:
    """Two triangles; (x0, y0) bottom left in pixels, v0 the atlas row at the top edge."""
    c = list(rgba)
    return np.array(
        [
            [x0, y0, u0, v1, *c],
            [x1, y0, u1, v1, *c],
            [x1, y1, u1, v0, *c],
            [x0, y0, u0, v1, *c],
            [x1, y1, u1, v0, *c],
            [x0, y1, u0, v0, *c],
        ],
        np.float32,
    )


def layout(text: str, atlas: GlyphAtlas, centred: bool = True) -> np.ndarray:
    """(6 * (1 + glyphs), 8) vertices of one label relative to its anchor (0, 0): the backdrop,
    then a quad per character, centred horizontally above the anchor (``centred``), or with the
    backdrop's lower left corner on it."""
    h, w = atlas.image.shape
    tw = atlas.width(text)
    left, bottom = (-round(tw / 2), LIFT_PX) if centred else (PAD_PX, 0)
    top = bottom + atlas.line_h + 2 * PAD_PX
    out = [_quad(left - PAD_PX, bottom, left + math.ceil(tw) + PAD_PX, top, -1.0, 0.0, -1.0, 0.0, BACKDROP_COLOR)]
    pen = float(left)
    for c in text:
        c = c if c in atlas.origin else "?"
        if c != " ":
            cx, cy = atlas.origin[c]
            x0 = round(pen) - 1
            out.append(
                _quad(
                    x0,
                    top - PAD_PX - atlas.line_h,
                    x0 + atlas.cell_w,
                    top - PAD_PX,
                    cx / w,
                    cy / h,
                    (cx + atlas.cell_w) / w,
                    (cy + atlas.line_h) / h,
                    TEXT_COLOR,
                )
            )
        pen += atlas.advance[c]
    return np.concatenate(out)


class GlyphQuads:
    """The GL side of text: the atlas texture, a vertex buffer that grows in powers of two and its
    vertex array, for :func:`layout`'s quads drawn with the ``labels`` program. The measurement
    labels and the HUD each hold one; nothing exists until the first text is drawn."""

    def __init__(self, ctx: moderngl.Context, programs, min_capacity: int):
        self.ctx = ctx
        self.programs = programs
        self.min_capacity = min_capacity
        self.prog = self.tex = self.buf = self.vao = None
        self.cap = 0

    def begin(self, atlas: GlyphAtlas, quads: np.ndarray, target_size: tuple[float, float]) -> None:
        """Upload ``quads`` and set the state that blends them over the bound target."""
        ctx = self.ctx
        if self.prog is None:
            self.prog = self.programs.get("labels", {})
        size = (atlas.image.shape[1], atlas.image.shape[0])
        if self.tex is None or self.tex.size != size:
            if self.tex is not None:
                self.tex.release()
            self.tex = ctx.texture(size, 1, atlas.image.tobytes())
            self.tex.filter = moderngl.NEAREST, moderngl.NEAREST
        if self.buf is None or len(quads) > self.cap:
            self._release_buffers()
            self.cap = max(self.min_capacity, 1 << int(np.ceil(np.log2(max(len(quads), 1)))))
            self.buf = ctx.buffer(reserve=self.cap * _FLOATS * 4)
            self.vao = ctx.vertex_array(self.prog, [(self.buf, "2f 2f 4f", "in_px", "in_uv", "in_color")])
        self.buf.orphan()
        self.buf.write(quads.tobytes())
        ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        ctx.enable(moderngl.BLEND)
        ctx.blend_func = moderngl.SRC_ALPHA, moderngl.ONE_MINUS_SRC_ALPHA
        self.tex.use(0)
        set_uniform(self.prog, "u_atlas", 0)
        set_uniform(self.prog, "u_target_size", target_size)

    def render(self, vertices: int, first: int = 0) -> None:
        self.vao.render(moderngl.TRIANGLES, vertices=vertices, first=first)

    def end(self) -> None:
        self.ctx.disable(moderngl.BLEND)
        self.ctx.enable(moderngl.DEPTH_TEST)

    def _release_buffers(self) -> None:
        for o in (self.vao, self.buf):
            if o is not None:
                o.release()
        self.vao = self.buf = None
        self.cap = 0

    def release(self) -> None:
        self._release_buffers()
        if self.tex is not None:
            self.tex.release()
        self.tex = None


class Labels:
    def __init__(self, ctx: moderngl.Context, programs):
        self.ctx = ctx
        self.programs = programs
        self.anchors = np.zeros((0, 3), np.float64)  # scene, float64
        self._homogeneous = np.zeros((0, 4), np.float64)
        self.texts: list[str] = []
        self._laid: tuple[int, np.ndarray, np.ndarray] | None = None  # (font px, vertices, label of each)
        self.gl = GlyphQuads(ctx, programs, min_capacity=256)

    def __len__(self) -> int:
        return len(self.texts)

    def set(self, anchors, texts: Sequence[str]) -> None:
        a = np.asarray(anchors, np.float64).reshape(-1, 3)
        if len(a) != len(texts):
            raise ValueError(f"overlay labels: {len(texts)} texts for {len(a)} measurements.")
        keep = np.isfinite(a).all(axis=1)
        self.anchors = a[keep]
        self._homogeneous = np.c_[self.anchors, np.ones(len(self.anchors))]
        self.texts = [str(t) for t, k in zip(texts, keep) if k]
        self._laid = None

    def _ready(self, px: int) -> GlyphAtlas:
        atlas = atlas_for(px)
        if self._laid is None or self._laid[0] != px:
            quads = [layout(t, atlas) for t in self.texts]
            owner = np.repeat(np.arange(len(quads)), [len(q) for q in quads])
            self._laid = (px, np.concatenate(quads) if quads else np.zeros((0, _FLOATS), np.float32), owner)
        return atlas

    def vertices(self, eyes: Sequence, eye_size) -> list[np.ndarray]:
        """Per eye, the label vertices in pixels of the double-width image (float64 projection of
        each anchor; a label whose anchor is behind the eye or far off its image is left out).
        One numpy pass over all labels: 0.08 / 0.10 / 0.26 ms a frame for 1 / 10 / 50 of them here."""
        w, h = eye_size
        _, quads, owner = self._laid
        ones = self._homogeneous
        per_eye = []
        for e, eye in enumerate(eyes):
            v = np.asarray(eye.view, np.float64).reshape(4, 4)
            p = np.asarray(eye.proj, np.float64).reshape(4, 4)
            clip = ones @ (p @ v).T
            wc = np.where(clip[:, 3] > 0, clip[:, 3], 1.0)
            x, y = (clip[:, 0] / wc * 0.5 + 0.5) * w, (clip[:, 1] / wc * 0.5 + 0.5) * h
            ok = (clip[:, 3] > 0) & (x > -w) & (x < 2 * w) & (y > -h) & (y < 2 * h)
            keep = ok[owner]
            out = quads[keep].copy()
            shift = np.empty((len(x), 2), np.float32)
            shift[:, 0], shift[:, 1] = np.round(x) + e * w, np.round(y)
            out[:, :2] += shift[owner[keep]]
            per_eye.append(out)
        return per_eye

    def draw(self, target: moderngl.Framebuffer, eyes: Sequence, eye_size) -> None:
        if not self.texts:
            return
        atlas = self._ready(font_px(int(eye_size[1])))
        per_eye = self.vertices(eyes, eye_size)
        if not sum(len(p) for p in per_eye):
            return
        w, h = eye_size
        target.use()
        self.gl.begin(atlas, np.concatenate(per_eye), (float(len(eyes) * w), float(h)))
        first = 0
        for e, part in enumerate(per_eye):
            if len(part):
                target.viewport = (0, 0, len(eyes) * w, h)
                target.scissor = (e * w, 0, w, h)  # a label at an eye's edge stays in that eye
                self.gl.render(len(part), first)
            first += len(part)
        target.scissor = None
        self.gl.end()

    def release(self) -> None:
        self.gl.release()
