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

from .labels import _FLOATS, PAD_PX, GlyphQuads, atlas_for, layout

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
        self.gl = GlyphQuads(ctx, programs, min_capacity=512)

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
        w, h = eye_size
        target.use()
        target.viewport = (0, 0, eyes * w, h)
        target.scissor = None
        self.gl.begin(atlas_for(self._laid[0]), quads, (float(eyes * w), float(h)))
        self.gl.render(len(quads))
        self.gl.end()

    def release(self) -> None:
        self.gl.release()
