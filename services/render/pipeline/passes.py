"""Image-space passes on the g-buffer: MSAA resolve, the post-processing chain, per-eye present (a copy).

Every pass is a fullscreen triangle over the double-width image (both eyes at once; kernels clamp
their fetches to the fragment's own eye half). The chain follows ``Options.post_chain`` - the
order is free, as in the paper's recursive post-processing stage - and ping-pongs between two
colour targets; hole filling writes depth too (two R32F targets), so passes after it see the
filled depth. The separable passes (fill, blur) are two 1-D passes each, as in the paper.
"""

from __future__ import annotations

import moderngl
import numpy as np

from .colors import BACKGROUND
from .gbuffer import GBuffer
from .gl import copy_image, zero_buffer
from .programs import Options, ProgramCache


def set_uniform(prog: moderngl.Program, name: str, value) -> None:
    """Set a uniform if the compiler kept it (unused uniforms are optimised away per variant)."""
    u = prog.get(name, None)
    if u is None:
        return
    if isinstance(value, (bytes, bytearray)):
        u.write(value)
    else:
        u.value = value


def ssao_kernel(n: int = 64, seed: int = 7) -> np.ndarray:
    """Hemisphere samples (z up), denser near the centre; deterministic so frames do not flicker."""
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(n, 3))
    v[:, 2] = np.abs(v[:, 2]) + 0.05
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    scale = 0.1 + 0.9 * (np.arange(n) / n) ** 2
    return (v * (rng.uniform(0.2, 1.0, size=(n, 1)) * scale[:, None])).astype(np.float32)


class Passes:
    def __init__(self, ctx: moderngl.Context, programs: ProgramCache):
        self.ctx = ctx
        self.programs = programs
        self._vaos: dict[int, moderngl.VertexArray] = {}
        self._kernel = ssao_kernel().tobytes()

    def _vao(self, prog: moderngl.Program) -> moderngl.VertexArray:
        vao = self._vaos.get(prog.glo)
        if vao is None:
            vao = self._vaos[prog.glo] = self.ctx.vertex_array(prog, [])
        return vao

    def _draw(
        self,
        variant: str,
        fbo: moderngl.Framebuffer,
        textures: dict[str, moderngl.Texture],
        uniforms: dict,
        viewport=None,
    ) -> None:
        self._run(self.programs.post(variant), fbo, textures, uniforms, viewport)

    def _run(self, prog, fbo, textures, uniforms, viewport=None) -> None:
        fbo.use()
        fbo.viewport = viewport or (0, 0) + fbo.size
        for unit, (name, tex) in enumerate(textures.items()):
            tex.use(unit)
            set_uniform(prog, name, unit)
        for name, value in uniforms.items():
            set_uniform(prog, name, value)
        self._vao(prog).render(moderngl.TRIANGLES, vertices=3)

    def resolve(self, gb: GBuffer) -> None:
        """Multisampled point image -> g-buffer colour + depth (closest sample)."""
        ctx = self.ctx
        ctx.depth_func = "1"  # always: every pixel gets the resolved depth
        self._draw("resolve", gb.fbo, {"u_color": gb.ms_color, "u_depth": gb.ms_depth}, {"u_samples": gb.msaa})
        ctx.depth_func = ">"

    def resolve_compute(self, gb: GBuffer, word_defines: dict, tiled: bool = True, query=None) -> None:
        """The compute rasterizer's words (storage binding 4) -> the g-buffer's colour and depth,
        ``tiled``: in the tiles its points flagged (binding 5; the g-buffer was cleared before
        the points), counting the pixels drawn into ``query``; else fullscreen. The mask goes on
        top after it; then words and flags are zeroed for the next frame. The barrier: llvmpipe
        runs a buffer clear at once, before the draws it has queued, the resolve's reads among
        them."""
        prog = self.programs.get("resolve_compute", dict(word_defines, TILED=tiled))
        gb.cs_tiles.bind_to_storage_buffer(5)
        gb.fbo.use()
        gb.fbo.viewport = (0, 0) + gb.fbo.size
        for name, value in (
            ("u_width", gb.size[0]),
            ("u_image", gb.size),
            ("u_tiles_row", gb.tiles[0]),
            ("u_background", tuple(c / 255.0 for c in BACKGROUND)),
        ):
            set_uniform(prog, name, value)
        self.ctx.depth_func = "1"  # always: every pixel gets its word's depth, or the far background
        if tiled:
            self.ctx.enable(moderngl.PROGRAM_POINT_SIZE)
            if query is not None:
                query.mglo.begin()
            self._vao(prog).render(moderngl.POINTS, vertices=gb.tiles[0] * gb.tiles[1])
            if query is not None:
                query.mglo.end()
        else:
            self._vao(prog).render(moderngl.TRIANGLES, vertices=3)
        self.ctx.depth_func = ">"
        self.ctx.memory_barrier(moderngl.SHADER_STORAGE_BARRIER_BIT | moderngl.BUFFER_UPDATE_BARRIER_BIT)
        zero_buffer(gb.cs_words)
        if tiled:
            zero_buffer(gb.cs_tiles)

    def post(self, gb: GBuffer, o: Options, projs: list[np.ndarray], near: float) -> moderngl.Texture:
        """Run the enabled post passes in order; returns the texture holding the final colour."""
        color, depth = gb.color, gb.depth
        if not o.post_chain:
            return color
        self.ctx.disable(moderngl.DEPTH_TEST)
        ping = 0
        common = {"u_eye_width": gb.eye_size[0], "u_near": float(near)}

        def out(with_depth: bool):
            nonlocal ping
            c = gb.ping[ping]
            d = gb.ping_depth[ping] if with_depth else None
            ping ^= 1
            return c, d

        for name in o.post_chain:
            if name == "fill":
                u = dict(
                    common,
                    u_half=o.fill_kernel // 2,
                    u_threshold=float(o.fill_threshold),
                    u_min_neighbors=int(o.fill_min_neighbors),
                )
                for axis in ("fill_x", "fill_y"):
                    c, d = out(True)
                    self._draw(axis, gb.target(c, d), {"u_color": color, "u_depth": depth}, u)
                    color, depth = c, d
            elif name == "blur":
                u = dict(common, u_radius=int(o.blur_radius))
                for axis in ("blur_x", "blur_y"):
                    c, _ = out(False)
                    self._draw(axis, gb.target(c), {"u_color": color, "u_depth": depth}, u)
                    color = c
            elif name == "edl":
                c, _ = out(False)
                self._draw(
                    "edl",
                    gb.target(c),
                    {"u_color": color, "u_depth": depth},
                    dict(common, u_radius=float(o.edl_radius), u_strength=float(o.edl_strength)),
                )
                color = c
            elif name == "ssao":
                pinfo = np.array([[p[0, 0], p[1, 1], p[0, 2], p[1, 2]] for p in (projs + projs)[:2]], np.float32)
                c, _ = out(False)
                self._draw(
                    "ssao",
                    gb.target(c),
                    {"u_color": color, "u_depth": depth},
                    dict(
                        common,
                        u_pinfo=pinfo.tobytes(),
                        u_radius=float(o.ssao_radius),
                        u_samples=int(o.ssao_samples),
                        u_kernel=self._kernel,
                    ),
                )
                color = c
        self.ctx.enable(moderngl.DEPTH_TEST)
        return color

    def present(self, gb: GBuffer, color: moderngl.Texture, eyes: int) -> None:
        """Copy each eye's half into its own texture (what the HMD backend submits).

        glCopyImageSubData rather than a fullscreen pass: a copy, no shading (on llvmpipe a
        fullscreen pass per eye cost ~4 ms at 640x720, the copy a fraction of that).
        """
        w, h = gb.eye_size
        for e in range(eyes):
            copy_image(color, (e * w, 0), gb.eye_color[e], (w, h))

    def release(self) -> None:
        for vao in self._vaos.values():
            vao.release()
        self._vaos.clear()
