"""The hidden-area mask (paper 3.2): each eye's invisible lens area drawn black at the nearest
depth before any point, so points there fail the depth test early.

The mesh comes with every frame's eye (the HMD's own); its GL buffer is kept per eye and rebuilt
only when the mesh's bytes change, so a frame costs one small draw per eye.
"""

from __future__ import annotations

import moderngl
import numpy as np


class HiddenAreaMask:
    def __init__(self, ctx: moderngl.Context, programs):
        self.ctx = ctx
        self.programs = programs
        self._bufs: dict[int, tuple[bytes, moderngl.Buffer, moderngl.VertexArray]] = {}

    def draw(self, eyes, target, halves) -> None:
        """Hidden-area triangles at depth 1.0 (nearest), black: later points fail the depth test there."""
        ctx = self.ctx
        target.use()
        for e, eye in enumerate(eyes):
            if eye.hidden_mesh is None or len(eye.hidden_mesh) == 0:
                continue
            mesh = np.ascontiguousarray(eye.hidden_mesh, np.float32)
            raw = mesh.tobytes()
            cached = self._bufs.get(e)
            if cached is None or cached[0] != raw:
                if cached is not None:
                    cached[2].release()
                    cached[1].release()
                buf = ctx.buffer(raw)
                prog = self.programs.post("hidden_mesh")  # compiled with the first mesh: off costs nothing
                cached = self._bufs[e] = (raw, buf, ctx.vertex_array(prog, [(buf, "2f", "in_pos")]))
            target.viewport = halves[e]
            cached[2].render(moderngl.TRIANGLES)

    def release(self) -> None:
        for _, buf, vao in self._bufs.values():
            vao.release()
            buf.release()
