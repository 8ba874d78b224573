"""The point pass: every resident node the frame draws, by multi-draw-indirect GL_POINTS or by the
compute rasterizer (config ``point_path``), into the g-buffer's point target.

Why one object apart from :class:`~services.render.pipeline.pipeline.PointPipeline`: these are
the GL calls whose count grows with the clouds drawn (one indirect draw per cloud and pass, one
compute dispatch per cloud and 65535 nodes), the part a change to a point technique touches. It
owns what only they use: the point programs of the current options, the VAO over the node
store's buffers, and the per-frame draw records and indirect commands
(:func:`frame.build_frame`), orphaned each frame so the GPU never stalls on last frame's.
"""

from __future__ import annotations

import moderngl
import numpy as np

from . import gl
from .frame import DRAW_FLOATS, INDIRECT_WORDS, Frame
from .node_store import NodeStore
from .passes import set_uniform
from .programs import (
    GL_POINTS_ABOVE_PX,
    Options,
    ProgramCache,
    compute_defines_for,
    point_defines_for,
    word_bits_of,
    word_defines,
)
from .views import near_of


class PointPass:
    def __init__(
        self, ctx: moderngl.Context, programs: ProgramCache, store: NodeStore, eye_size: tuple[int, int], max_nodes: int
    ):
        self.ctx = ctx
        self.programs = programs
        self.store = store
        self.eye_size = eye_size
        self.opts = Options()
        self._draw_buf = ctx.buffer(reserve=max_nodes * DRAW_FLOATS * 4)
        self._indirect = ctx.buffer(reserve=max_nodes * INDIRECT_WORDS * 4)
        self._indirect_cs = ctx.buffer(reserve=max_nodes * INDIRECT_WORDS * 4)
        #: the compute path hands nodes whose points are larger than this (px) to GL_POINTS in
        #: the same frame: a splat costs the compute path one atomic per covered pixel, GL_POINTS
        #: about the same per point at any size (see bench/RESULTS.md "compute point path")
        self.gl_points_above_px = GL_POINTS_ABOVE_PX
        #: nodes of the last compute frame drawn by GL_POINTS (their points are too large)
        self.gl_points_nodes = 0
        self.prog = None
        self.compute_progs: dict[bool, moderngl.ComputeShader] = {}
        self.vao = None
        #: the compute rasterizer's word: 64 bits where the driver has 64-bit atomics, else 32
        self.word_bits = word_bits_of(ctx.extensions)
        #: the pool's positions as an RGB32F buffer texture for the compute rasterizer, where the
        #: driver's buffer textures hold the whole pool (0: it reads the storage buffer)
        self.positions_texture = 0
        if store.alloc.capacity <= gl.max_texture_buffer_size():
            self.positions_texture = gl.buffer_texture(store.positions, gl.GL_RGB32F)

    def configure(self, o: Options) -> None:
        """The programs of these options (compiled once per variant) and a VAO for them."""
        self.opts = o
        self.prog = self.programs.get("points", point_defines_for(o))
        self.compute_progs = {}
        if o.point_path != "gl_points":  # with and without the resolve's tile flags
            for mark in (True, False):
                defines = compute_defines_for(o, self.word_bits, bool(self.positions_texture), mark)
                self.compute_progs[mark] = self.programs.get("points_compute", defines)
        self._make_vao()

    @property
    def word_defines(self) -> dict:
        """The defines of the compute path's word, for its resolve pass."""
        return word_defines(self.word_bits, self.opts.compute_depth_bits)

    def _make_vao(self) -> None:
        """Point VAO: per-vertex position + attribute word, per-draw records as instanced attributes."""
        if self.vao is not None:
            self.vao.release()
        prog = self.prog
        content = [(self.store.positions, "3f", "in_pos")]
        if prog.get("in_attr", None) is not None:  # elevation/level read no attribute word
            content.append((self.store.attributes, "u", "in_attr"))
        names = [n for n in ("in_c0", "in_c1", "in_info") if prog.get(n, None) is not None]
        fmt = " ".join("4f" if prog.get(n, None) is not None else "16x" for n in ("in_c0", "in_c1", "in_info"))
        content.append((self._draw_buf, fmt + "/i", *names))  # a variant may not read all three
        # no skip_errors: with it, moderngl trips over gl_InstanceID (location -1) and raises
        # GL_INVALID_VALUE in the single-pass-stereo variants without an attribute word
        self.vao = self.ctx.vertex_array(prog, content)
        if self.opts.single_pass_stereo:  # both eye instances of a draw read the same record
            for name in ("in_c0", "in_c1", "in_info"):
                member = prog.get(name, None)
                if member is not None:
                    gl.attrib_divisor(self.vao, member.location, 2)

    def write(self, fr: Frame, path: str = "gl_points") -> None:
        """The frame's draw records and indirect commands into their GPU buffers (grown as needed).
        The compute path: its own commands, where a node with points larger than
        :attr:`gl_points_above_px` has no points, and those nodes alone in the GL_POINTS ones."""
        if fr.nodes * INDIRECT_WORDS * 4 > self._indirect.size:
            self._indirect.orphan(fr.nodes * INDIRECT_WORDS * 8)
            self._indirect_cs.orphan(fr.nodes * INDIRECT_WORDS * 8)
            self._draw_buf.orphan(fr.nodes * DRAW_FLOATS * 8)
            self._make_vao()
        self.gl_points_nodes = 0
        if not fr.nodes:
            return
        # orphan first: the GPU may still read last frame's records; new storage, no stall
        self._draw_buf.orphan()
        self._draw_buf.write(fr.draws)
        self._indirect.orphan()
        if path != "compute":
            self._indirect.write(fr.indirect)  # buffer protocol: no intermediate bytes copy
            return
        size = np.clip(fr.draws[:, 8], 0.5, 255.0) if self.opts.adaptive else np.full(fr.nodes, self.opts.point_size_px)
        large = np.maximum(size, 1.0) > self.gl_points_above_px
        self.gl_points_nodes = int(np.count_nonzero(large))
        cs, gl_share = fr.indirect, fr.indirect
        if self.gl_points_nodes:
            cs, gl_share = fr.indirect.copy(), fr.indirect.copy()
            cs[large, 0] = 0
            gl_share[~large, 0] = 0
        self._indirect_cs.orphan()
        self._indirect_cs.write(cs)
        self._indirect.write(gl_share)

    def _elevation(self) -> tuple[float, float]:
        """The elevation ramp: the config's ends, else the resident points' range."""
        o = self.opts
        zmin, zmax = self.store.z_range
        lo = o.elevation_min if o.elevation_min is not None else (zmin if np.isfinite(zmin) else 0.0)
        hi = o.elevation_max if o.elevation_max is not None else (zmax if np.isfinite(zmax) else 1.0)
        return float(lo), float(hi)

    def draw(self, eyes, fr: Frame, target, halves, sps: bool) -> None:
        """One multi-draw-indirect per cloud and pass (two passes, or one single-pass-stereo pass)."""
        ctx, o, prog = self.ctx, self.opts, self.prog
        if fr.nodes == 0:
            return
        projs = [np.asarray(e.proj, np.float64) for e in eyes]
        projs = (projs + projs)[:2]
        set_uniform(prog, "u_eye_size", self.eye_size)
        set_uniform(prog, "u_size", float(o.point_size_px))
        set_uniform(prog, "u_border_shrink", float(o.stereo_border_shrink))
        set_uniform(prog, "u_focal_px", tuple(float(p[1, 1] * self.eye_size[1] / 2) for p in projs))
        set_uniform(prog, "u_near", near_of(projs[0]))
        set_uniform(prog, "u_elevation", self._elevation())
        ctx.enable(moderngl.PROGRAM_POINT_SIZE)
        passes = [None] if sps else list(range(len(eyes)))
        if sps:
            target.viewport = (0, 0) + target.size
            ctx.enable_direct(gl.GL_CLIP_DISTANCE0)
        for e in passes:
            if e is not None:
                set_uniform(prog, "u_eye", e)
                target.viewport = halves[e]
                target.scissor = halves[e]
            for cloud, first, count in fr.groups:
                set_uniform(prog, "u_pr0", fr.pr[cloud, 0].T.tobytes())  # column-major
                set_uniform(prog, "u_pr1", fr.pr[cloud, 1].T.tobytes())
                set_uniform(prog, "u_zrow", tuple(float(v) for v in fr.zrow[cloud]))
                self.vao.render_indirect(self._indirect, moderngl.POINTS, count, first)
        if sps:
            ctx.disable_direct(gl.GL_CLIP_DISTANCE0)
        target.scissor = None

    def draw_compute(self, eyes, fr: Frame, gb, mark_tiles: bool = True) -> None:
        """The compute rasterizer: one dispatch per cloud of an atomic max of (depth, colour)
        words into the g-buffer's word buffer, which is left bound for the resolve pass. One
        workgroup per node, both eyes in the same dispatch, each point splatted at its size;
        ``mark_tiles``: each point also flags the resolve tiles it touches."""
        ctx, o, prog = self.ctx, self.opts, self.compute_progs[mark_tiles]
        gb.cs_words.bind_to_storage_buffer(4)
        gb.cs_tiles.bind_to_storage_buffer(5)
        if not fr.nodes:
            return
        if self.positions_texture:
            gl.bind_texture_unit(0, self.positions_texture)
        else:
            self.store.positions.bind_to_storage_buffer(0)
        self.store.attributes.bind_to_storage_buffer(1)
        self._indirect_cs.bind_to_storage_buffer(2)
        self._draw_buf.bind_to_storage_buffer(3)
        projs = [np.asarray(e.proj, np.float64) for e in eyes]
        projs = (projs + projs)[:2]
        set_uniform(prog, "u_eye_size", self.eye_size)
        set_uniform(prog, "u_eyes", len(eyes))
        set_uniform(prog, "u_elevation", self._elevation())
        set_uniform(prog, "u_size", float(o.point_size_px))
        set_uniform(prog, "u_focal_px", tuple(float(p[1, 1] * self.eye_size[1] / 2) for p in projs))
        set_uniform(prog, "u_near", near_of(projs[0]))
        set_uniform(prog, "u_tiles_row", gb.tiles[0])
        for cloud, first, count in fr.groups:
            set_uniform(prog, "u_pr0", fr.pr[cloud, 0].T.tobytes())
            set_uniform(prog, "u_pr1", fr.pr[cloud, min(1, fr.pr.shape[1] - 1)].T.tobytes())
            set_uniform(prog, "u_zrow", tuple(float(v) for v in fr.zrow[cloud]))
            for at in range(int(first), int(first) + int(count), 65535):  # GL's minimum group limit
                set_uniform(prog, "u_first", at)
                prog.run(group_x=min(65535, int(first) + int(count) - at))
        ctx.memory_barrier(moderngl.SHADER_STORAGE_BARRIER_BIT)

    def release(self) -> None:
        if self.positions_texture:
            gl.delete_texture(self.positions_texture)
            self.positions_texture = 0
        self.vao.release()
        for b in (self._draw_buf, self._indirect, self._indirect_cs):
            b.release()
