"""The heads-up display of the desktop view: a few lines of text in each eye image's top left
corner (frame rate, points drawn, the budget, the colour scheme, the CRS unit; config ``hud``).

Why in the pipeline: it is drawn into the final image after the post chain, like the measuring
overlay, so it shows in the window and in a screenshot, and no post pass smears it. It reuses the
measurement labels' glyph atlas, layout and program (:mod:`labels`): the text is laid out again
only when it changes (the render service changes it a few times a second), and a frame costs one
draw. No text, no cost: the program and the atlas are made on the first line.
"""

from __future__ import annotations

from collections.abc import Sequence

import moderngl
import numpy as np

from .labels import _FLOATS, PAD_PX, atlas_for, layout
from .passes import set_uniform

MARGIN_PX = 8  # from the image's top left corner


def hud_font_px(eye_height: int) -> int:
    """Text height: ~1/50 of the image height (16 px at 800), 11..24 px."""
    return int(min(24, max(11, round(eye_height / 50))))


class Hud:
    def __init__(self, ctx: moderngl.Context, programs):
        self.ctx = ctx
        self.programs = programs
        self.lines: list[str] = []
        self._laid: tuple | None = None  # (font px, eye size, eyes, vertices)
        self._prog = self._tex = self._buf = self._vao = None
        self._cap = 0

    def __len__(self) -> int:
        return len(self.lines)

    def set(self, lines: Sequence[str]) -> None:
        lines = [str(t) for t in lines]
        if lines != self.lines:
            self.lines = lines
            self._laid = None

    def vertices(self, eye_size, eyes: int) -> np.ndarray:
        """The lines' quads in pixels of the (eyes * width) image, stacked down from each eye's top left."""
        w, h = int(eye_size[0]), int(eye_size[1])
        px = hud_font_px(h)
        if self._laid is not None and self._laid[:3] == (px, (w, h), eyes):
            return self._laid[3]
        atlas = atlas_for(px)
        step = atlas.line_h + 2 * PAD_PX
        parts = []
        for i, text in enumerate(self.lines):
            q = layout(text, atlas, centred=False)
            for e in range(eyes):
                p = q.copy()
                p[:, 0] += MARGIN_PX + e * w
                p[:, 1] += h - MARGIN_PX - (i + 1) * step
                parts.append(p)
        out = np.concatenate(parts) if parts else np.zeros((0, _FLOATS), np.float32)
        self._laid = (px, (w, h), eyes, out)
        return out

    def draw(self, target: moderngl.Framebuffer, eye_size, eyes: int) -> None:
        if not self.lines:
            return
        quads = self.vertices(eye_size, eyes)
        atlas = atlas_for(self._laid[0])
        ctx = self.ctx
        if self._prog is None:
            self._prog = self.programs.get("labels", {})
        size = (atlas.image.shape[1], atlas.image.shape[0])
        if self._tex is None or self._tex.size != size:
            if self._tex is not None:
                self._tex.release()
            self._tex = ctx.texture(size, 1, atlas.image.tobytes())
            self._tex.filter = moderngl.NEAREST, moderngl.NEAREST
        if self._buf is None or len(quads) > self._cap:
            self._release_buffers()
            self._cap = max(512, 1 << int(np.ceil(np.log2(max(len(quads), 1)))))
            self._buf = ctx.buffer(reserve=self._cap * _FLOATS * 4)
            self._vao = ctx.vertex_array(self._prog, [(self._buf, "2f 2f 4f", "in_px", "in_uv", "in_color")])
        self._buf.orphan()
        self._buf.write(quads.tobytes())
        w, h = eye_size
        ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        ctx.enable(moderngl.BLEND)
        ctx.blend_func = moderngl.SRC_ALPHA, moderngl.ONE_MINUS_SRC_ALPHA
        target.use()
        target.viewport = (0, 0, eyes * w, h)
        target.scissor = None
        self._tex.use(0)
        set_uniform(self._prog, "u_atlas", 0)
        set_uniform(self._prog, "u_target_size", (float(eyes * w), float(h)))
        self._vao.render(moderngl.TRIANGLES, vertices=len(quads))
        ctx.disable(moderngl.BLEND)
        ctx.enable(moderngl.DEPTH_TEST)

    def _release_buffers(self) -> None:
        for o in (self._vao, self._buf):
            if o is not None:
                o.release()
        self._vao = self._buf = None
        self._cap = 0

    def release(self) -> None:
        self._release_buffers()
        if self._tex is not None:
            self._tex.release()
        self._tex = None
