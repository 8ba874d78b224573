"""The point draws of a frame, between the clear and the image passes: the hidden-area mask and
the points, by multi-draw-indirect GL_POINTS or by the compute rasterizer.

Why apart from :mod:`pipeline`: these are the GL calls whose count grows with the clouds drawn
(one indirect draw per cloud and pass, one compute dispatch per cloud and 65535 nodes), the part
a change to a point technique touches; the frame's order and bookkeeping stay in
:class:`~services.render.pipeline.pipeline.PointPipeline`. A mix-in of it, which holds ``ctx``,
``opts``, ``gbuf``, ``res``, ``eye_size``, ``point_prog``, ``point_vao``, ``compute_progs``,
``mask_prog``, ``passes``, ``_mask_bufs``, ``_indirect`` and ``_draw_buf``.
"""
from __future__ import annotations

import numpy as np
import moderngl

from . import gl
from .passes import set_uniform
from .views import near_of


class PointDraws:
    def _mask(self, eyes, target, halves) -> None:
        """Hidden-area triangles at depth 1.0 (nearest), black: later points fail the depth test there."""
        ctx = self.ctx
        target.use()
        for e, eye in enumerate(eyes):
            if eye.hidden_mesh is None or len(eye.hidden_mesh) == 0:
                continue
            mesh = np.ascontiguousarray(eye.hidden_mesh, np.float32)
            raw = mesh.tobytes()
            cached = self._mask_bufs.get(e)
            if cached is None or cached[0] != raw:
                if cached is not None:
                    cached[2].release()
                    cached[1].release()
                buf = ctx.buffer(raw)
                cached = self._mask_bufs[e] = (raw, buf, ctx.vertex_array(self.mask_prog, [(buf, "2f", "in_pos")]))
            target.viewport = halves[e]
            cached[2].render(moderngl.TRIANGLES)

    def _points(self, eyes, fr, target, halves, sps: bool) -> None:
        """One multi-draw-indirect per cloud and pass (two passes, or one single-pass-stereo pass)."""
        ctx, o, prog = self.ctx, self.opts, self.point_prog
        if fr.nodes == 0:
            return
        projs = [np.asarray(e.proj, np.float64) for e in eyes]
        projs = (projs + projs)[:2]
        set_uniform(prog, "u_eye_size", self.eye_size)
        set_uniform(prog, "u_size", float(o.point_size_px))
        set_uniform(prog, "u_border_shrink", float(o.stereo_border_shrink))
        set_uniform(prog, "u_focal_px", tuple(float(p[1, 1] * self.eye_size[1] / 2) for p in projs))
        set_uniform(prog, "u_near", near_of(projs[0]))
        zmin, zmax = self.res.z_range
        lo = o.elevation_min if np.isfinite(o.elevation_min) else (zmin if np.isfinite(zmin) else 0.0)
        hi = o.elevation_max if np.isfinite(o.elevation_max) else (zmax if np.isfinite(zmax) else 1.0)
        set_uniform(prog, "u_elevation", (float(lo), float(hi)))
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
                set_uniform(prog, "u_pr0", fr.pr[cloud, 0].T.tobytes())     # column-major
                set_uniform(prog, "u_pr1", fr.pr[cloud, 1].T.tobytes())
                set_uniform(prog, "u_zrow", tuple(float(v) for v in fr.zrow[cloud]))
                self.point_vao.render_indirect(self._indirect, moderngl.POINTS, count, first)
        if sps:
            ctx.disable_direct(gl.GL_CLIP_DISTANCE0)
        target.scissor = None

    def _points_compute(self, eyes, fr) -> None:
        """The compute rasterizer: depth words (atomic max), the winners' colours, then a resolve
        pass into the g-buffer (depth test greater: the mask keeps its pixels). One workgroup
        per node, both eyes in the same dispatch; every point is 1 px (sizes are ignored)."""
        ctx, gb = self.ctx, self.gbuf
        if fr.nodes:
            self.res.positions.bind_to_storage_buffer(0)
            self.res.attributes.bind_to_storage_buffer(1)
            self._indirect.bind_to_storage_buffer(2)
            self._draw_buf.bind_to_storage_buffer(3)
            zmin, zmax = self.res.z_range
            o = self.opts
            lo = o.elevation_min if np.isfinite(o.elevation_min) else (zmin if np.isfinite(zmin) else 0.0)
            hi = o.elevation_max if np.isfinite(o.elevation_max) else (zmax if np.isfinite(zmax) else 1.0)
            gb.cs_depth.bind_to_storage_buffer(4)
            gb.cs_color.bind_to_storage_buffer(5)
            for prog in self.compute_progs:
                set_uniform(prog, "u_eye_size", self.eye_size)
                set_uniform(prog, "u_eyes", len(eyes))
                set_uniform(prog, "u_elevation", (float(lo), float(hi)))
                for cloud, first, count in fr.groups:
                    set_uniform(prog, "u_pr0", fr.pr[cloud, 0].T.tobytes())
                    set_uniform(prog, "u_pr1", fr.pr[cloud, min(1, fr.pr.shape[1] - 1)].T.tobytes())
                    set_uniform(prog, "u_zrow", tuple(float(v) for v in fr.zrow[cloud]))
                    for at in range(int(first), int(first) + int(count), 65535):   # GL's minimum group limit
                        set_uniform(prog, "u_first", at)
                        prog.run(group_x=min(65535, int(first) + int(count) - at))
                ctx.memory_barrier()
        gb.cs_depth.bind_to_storage_buffer(4)
        gb.cs_color.bind_to_storage_buffer(5)
        self.passes.resolve_compute(gb)
        ctx.memory_barrier()
