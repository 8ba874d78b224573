"""PointPipeline: one frame of the resident nodes, from the clear to the per-eye images.

Frame order (paper Fig. 2 / DESIGN "Rendering"): clear (reverse-Z: depth 0, colour the opaque
``colors.BACKGROUND``) -> hidden-area mask (black) at depth 1.0 -> all nodes of a cloud in one
glMultiDrawArraysIndirect per pass (two passes, or one instanced single-pass-stereo pass) -> MSAA resolve -> post chain ->
measuring overlay (markers, lines; config ``overlay``) -> heads-up display (the desktop view's) ->
per-eye present (a copy). A mono view (one eye) draws an image one eye wide.
The Python cost per frame is a constant number of GL calls per cloud plus the vectorised
:func:`frame.build_frame`; nothing waits for the GPU. The pipeline keeps the order and the
frame's bookkeeping; each step is an object that owns its own GL state: the node store
(:mod:`node_store`), the mask (:mod:`hidden_area`), the point pass (:mod:`point_pass`), the
image passes (:mod:`passes`, :mod:`gbuffer`) and the overlay (:mod:`overlay`).
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence

import moderngl
import numpy as np

from protocol.camera import EYE_NEAR
from services.render.point_renderer import EyeView, NodeDraw, NodeDraws

from . import gl
from .colors import BACKGROUND
from .frame import build_frame
from .gbuffer import GBuffer
from .hidden_area import HiddenAreaMask
from .hud import Hud
from .node_store import NodeStore
from .overlay import OverlayPass
from .passes import Passes
from .path_choice import PathChoice
from .point_pass import PointPass
from .programs import Options, ProgramCache, options_from
from .resolve_choice import LAG, TILED_BELOW, TILED_BELOW_SPLATS, ResolveChoice
from .views import near_of, perspective


def notes_for(o: Options) -> list[str]:
    """What the pipeline turns off or cannot honour for this combination, in one sentence each."""
    notes = []
    if o.paraboloids:
        notes.append(
            "paraboloids on: fragments write depth, so early depth testing is off; "
            "reverse painter's sorting is skipped (it saves nothing without early-z) and the "
            "hidden-area mask still masks but is tested late"
        )
    if o.single_pass_stereo and o.paraboloids:
        notes.append("single-pass stereo with paraboloids: border shrinking only, spilled fragments are not discarded")
    if o.msaa and o.post_chain:
        notes.append(f"msaa {o.msaa}x: post passes run on the resolved image (depth = closest sample)")
    if o.point_path == "compute" and o.msaa:
        notes.append(f"point path compute: msaa {o.msaa}x does not apply to it (one word per pixel)")
    if o.point_path == "compute" and o.single_pass_stereo:
        notes.append("point path compute: both eyes are one dispatch already (single-pass stereo does not apply)")
    if o.point_path == "auto":
        notes.append(
            "point path auto: gl_points (msaa on)"
            if o.msaa
            else "point path auto: both paths are timed on the first frames with points, the faster is kept"
        )
    if o.round_points and o.point_path == "gl_points":
        notes.append("round points: fragments outside the disk are discarded (depth written late)")
    return notes


class PointPipeline:
    name = "pipeline"

    def __init__(
        self,
        ctx: moderngl.Context,
        eye_size: tuple[int, int],
        config: Mapping,
        capacity_points: int,
        max_nodes: int = 1 << 16,
        eyes: int = 2,
    ):
        gl.require(ctx)
        self.ctx = ctx
        self.eye_size = (int(eye_size[0]), int(eye_size[1]))
        self.eyes = int(eyes)  # 2, or 1 for a mono view; a frame with another count reallocates
        self.programs = ProgramCache(ctx)
        self.passes = Passes(ctx, self.programs)
        self.overlay = OverlayPass(ctx, self.programs)
        self.hud = Hud(ctx, self.programs)
        self.store = NodeStore(ctx, capacity_points, max_nodes)
        self.hidden_area = HiddenAreaMask(ctx, self.programs)
        self.point_pass = PointPass(ctx, self.programs, self.store, self.eye_size, max_nodes)
        self._queries = [ctx.query(time=True) for _ in range(3)]
        self._resolve_queries = [ctx.query(samples=True) for _ in range(LAG + 1)]  # tiled resolves: pixels
        self.resolve_choice = ResolveChoice()  # per configuration: see configure
        self._frame = 0
        self.gbuf: GBuffer | None = None
        self._uploaded = 0
        self.opts = Options()
        self.notes: list[str] = []
        self.path_choice: PathChoice | None = None
        #: a benchmark's switch: each frame waits for the GPU after every stage and reports
        #: ``stages_ms`` (stage -> (wall ms, CPU ms of all threads)); off, nothing waits
        self.profile_stages = False
        self._stages: dict[str, tuple[float, float]] = {}
        self._stage_at = (0.0, 0.0)
        self.configure(config)

    # -- configuration -----------------------------------------------------------------------
    def configure(self, config: Mapping) -> list[str]:
        """Apply a config (variants compile, targets (de)allocate); returns notes for the user. Where
        nothing the pipeline draws with changed, nothing is redone: its choices and their timings
        are kept."""
        o = options_from(config)
        if self.path_choice is not None and o == self.opts:
            return list(self.notes)
        self.path_choice = self._path_choice(o)  # a new config is timed anew
        self.opts = o
        self.point_pass.configure(o)
        one_px = not o.adaptive and not o.round_points and not o.paraboloids and o.point_size_px <= 1.0
        self.resolve_choice = ResolveChoice(TILED_BELOW if one_px else TILED_BELOW_SPLATS)
        self._targets()
        self.notes = notes_for(o)
        return list(self.notes)

    @staticmethod
    def _path_choice(o: Options) -> PathChoice:
        """The point path of these options: fixed, or (auto) to be timed; msaa keeps gl_points."""
        if o.point_path != "auto":
            return PathChoice(only=o.point_path, reason="configured")
        if o.msaa:
            return PathChoice(only="gl_points", reason=f"msaa {o.msaa}x: the compute path has no multisampling")
        return PathChoice()

    @property
    def point_path(self) -> str:
        """The point path the next frame draws with (``auto``: the one being timed, then the faster)."""
        return self.path_choice.next_path()

    def resize(self, eye_size: tuple[int, int], eyes: int | None = None) -> None:
        """Draw at a new per-eye size (a resized window) and eye count from the next frame on."""
        self.eye_size = (int(eye_size[0]), int(eye_size[1]))
        self.eyes = self.eyes if eyes is None else int(eyes)
        self.point_pass.eye_size = self.eye_size
        self._targets()

    def _targets(self) -> None:
        if self.gbuf is None or not self.gbuf.matches(self.eye_size, self.opts, self.eyes, self.point_pass.word_bits):
            if self.gbuf is not None:
                self.gbuf.release()
            self.gbuf = GBuffer(self.ctx, self.eye_size, self.opts, self.eyes, self.point_pass.word_bits)

    # -- node storage ------------------------------------------------------------------------
    def upload(
        self, key: int, layout: str, count: int, data, origin, model, depth: int, color_scheme: str | None = None
    ) -> bool:
        """Copy a node's slot bytes into the pool; False when the pool has no room (evict first).

        ``color_scheme`` is informational (the layout says how the attribute is packed). The
        per-frame upload budget is the render loop's to keep: :meth:`upload_budget_left`.
        """
        ok = self.store.upload(int(key), layout, count, data, origin, model, depth)
        if ok:
            self._uploaded += int(count)
        return ok

    def evict(self, key: int) -> None:
        self.store.evict(int(key))

    def resident(self) -> set[int]:
        return self.store.resident()

    def set_model(self, keys, model) -> None:
        """New float64 model matrix for resident nodes (a cloud transform); takes effect next frame."""
        self.store.set_model(keys, model)

    def upload_budget_left(self) -> int:
        """Points the render loop may still upload before the next frame (config upload_budget)."""
        return max(0, self.opts.upload_budget - self._uploaded)

    def pool_stats(self) -> dict:
        """Pool occupancy: resident nodes and points, free points, the largest free range."""
        a = self.store.alloc
        return {
            "nodes": self.store.nodes,
            "points": a.used_points,
            "free_points": a.free_points,
            "largest_free": a.largest_free,
            "capacity": a.capacity,
        }

    def eye_projection(self, tangents, gl_projection=None) -> np.ndarray:
        """The reverse-Z projection of an eye's tangents (the HMD's own projection is not used)."""
        return perspective(*tangents, EYE_NEAR)

    def set_overlay(self, points, segments=(), point_colors=None, segment_colors=None, labels=None) -> None:
        """The measuring overlay from the next frame on: ``points`` (n, 3) float64 *scene*
        coordinates (markers), ``segments`` (m, 2) point indices (a line each), ``labels`` a text
        per segment; see :mod:`overlay`."""
        self.overlay.set(points, segments, point_colors, segment_colors, labels)

    def set_hud(self, lines) -> None:
        """The heads-up display's lines from the next frame on (none: no display); see :mod:`hud`."""
        self.hud.set(lines)

    def set_pointers(self, rays) -> None:
        """Controller pointer rays for the next frame: (origin xyz, direction xyz) each, float64
        scene coordinates; see :meth:`overlay.OverlayPass.set_pointers`."""
        self.overlay.set_pointers(rays)

    # -- frame ---------------------------------------------------------------------------------
    def render(self, eyes: Sequence[EyeView], draws: Sequence[NodeDraw] | NodeDraws) -> dict:
        """Draw one frame of the resident subset of ``draws`` for one or two eyes.

        ``draws`` in the selection's order (front to back); with reverse_painter the pipeline only
        re-sorts a list that is clearly out of order, without it draws in pool order. A
        :class:`NodeDraws` avoids the per-item conversion. Returns ``cpu_ms`` (this call), ``prep_ms`` (its node-count-dependent part;
        ``prep_thread_ms`` the same as this thread's CPU time, immune to preemption),
        ``gpu_ms`` (timer query of the frame two frames back, None until known), ``points``,
        ``nodes``. Nothing here waits for the GPU.
        """
        t_start, c_start = time.perf_counter(), time.thread_time()
        n_eyes = len(eyes)
        if n_eyes != self.eyes:
            self.resize(self.eye_size, n_eyes)
        ctx, o, gb = self.ctx, self.opts, self.gbuf
        dl = NodeDraws.of(draws)
        path, timing = self.path_choice.next_path(), self.path_choice.measuring
        sps = o.single_pass_stereo and n_eyes == 2 and path != "compute"
        fr = build_frame(
            self.store,
            dl.keys,
            dl.point_size_px,
            [e.view for e in eyes],
            [e.proj for e in eyes],
            2 if sps else 1,
            self._order(o, path),
            dl.counts,
        )
        self._uploaded = 0
        self.point_pass.write(fr, path)
        t_prep, c_prep = time.perf_counter(), time.thread_time()

        if timing:  # auto: this frame is timed from an idle GPU to its end
            ctx.finish()
            t_timed = time.perf_counter()
        self._stage(None)
        q = self._queries[self._frame % 3]
        q.mglo.begin()
        gl.reverse_z(ctx)
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.disable(moderngl.BLEND | moderngl.CULL_FACE)
        target = gb.point_target(path)
        target.use()
        ctx.scissor = None
        w, h = self.eye_size
        halves = [(0, 0, w, h), (w, 0, w, h)]
        resolve_query = None
        if path == "compute":  # the resolve writes every pixel (fullscreen) or the flagged tiles
            tiled = self.resolve_choice.tiled()
            if tiled:  # unflagged tiles stay as cleared; the mask goes on top after the resolve
                gl.clear_texture(gb.color, (*BACKGROUND, 255))
                gl.clear_texture(gb.depth, 0.0)
                resolve_query = self._resolve_queries[self.resolve_choice.slot]
            self.point_pass.draw_compute(eyes, fr, gb, tiled)
            self._stage("dispatch")
            self.passes.resolve_compute(gb, self.point_pass.word_defines, tiled, resolve_query)
            self._stage("resolve")
            if self.point_pass.gl_points_nodes:  # the nodes of large points: GL_POINTS on top
                self.point_pass.draw(eyes, fr, target, halves, False)
                self._stage("points")
            if o.hidden_mesh:
                ctx.depth_func = ">="  # over a point at the near plane too, as when drawn first
                self.hidden_area.draw(eyes, target, halves)
                ctx.depth_func = ">"
            target.viewport = (0, 0) + target.size
        else:
            target.clear(*(c / 255.0 for c in BACKGROUND), 1.0, depth=0.0)  # opaque sky, reverse-Z far
            if o.hidden_mesh:
                self.hidden_area.draw(eyes, target, halves)
            self.point_pass.draw(eyes, fr, target, halves, sps)
            self._stage("points")
            if gb.ms_fbo is not None:
                self.passes.resolve(gb)
        self._stage("mask, msaa resolve")
        near = near_of(eyes[0].proj)
        final = self.passes.post(gb, o, [np.asarray(e.proj) for e in eyes], near)
        self._stage("post")
        if o.overlay and len(self.overlay):
            self.overlay.draw(gb.target(final), gb.depth, eyes, self.eye_size)
        if len(self.hud):
            self.hud.draw(gb.target(final), self.eye_size, n_eyes)
        self.passes.present(gb, final, n_eyes)
        self._stage("overlay and present")
        q.mglo.end()
        if path == "compute":
            self.resolve_choice.frame_done(resolve_query, gb.size[0] * gb.size[1])
        if timing:
            ctx.finish()
            self.path_choice.record(path, (time.perf_counter() - t_timed) * 1e3, fr.points)
        else:
            self.path_choice.seen(fr.points)
        gpu_ms = None
        if self._frame > 1:
            # the query of two frames ago: done by now on a GPU running a frame behind. Reading
            # ``elapsed`` still blocks until the result is ready if the GPU is further behind;
            # a non-blocking read needs GL_QUERY_RESULT_AVAILABLE on the query's GL name, which
            # moderngl 5.x's Query does not expose (no glo, no availability call): not done here.
            ns = self._queries[(self._frame - 2) % 3].elapsed
            gpu_ms = ns / 1e6 if 0 < ns < 0xFFFFFFFF else None  # llvmpipe's first result is bogus
        self._frame += 1
        t_end = time.perf_counter()
        return {
            "cpu_ms": (t_end - t_start) * 1e3,
            "prep_ms": (t_prep - t_start) * 1e3,
            "prep_thread_ms": (c_prep - c_start) * 1e3,
            "gpu_ms": gpu_ms,
            "points": fr.points,
            "nodes": fr.nodes,
            "point_path": path,
            "gl_points_nodes": fr.nodes if path != "compute" else self.point_pass.gl_points_nodes,
            "resolve": ("tiled" if resolve_query is not None else "fullscreen") if path == "compute" else None,
        } | ({"stages_ms": dict(self._stages)} if self.profile_stages else {})

    def _stage(self, name: str | None) -> None:
        """With ``profile_stages``: wait for the GPU, book the time since the last stage to ``name``
        (None: start the frame's stages)."""
        if not self.profile_stages:
            return
        self.ctx.finish()
        now = (time.perf_counter(), time.process_time())
        if name is None:
            self._stages = {}
        else:
            self._stages[name] = ((now[0] - self._stage_at[0]) * 1e3, (now[1] - self._stage_at[1]) * 1e3)
        self._stage_at = now

    @staticmethod
    def _order(o: Options, path: str = "gl_points") -> str:
        """Reverse painter's on: front to back. Off: pool order (the selection always sends the
        list front to back, so off must un-order it). Paraboloids: as given (no early-z to feed).
        The compute path: always front to back, its image does not depend on the order and a
        nearer word already in a pixel spares a farther point's atomic."""
        if path == "compute":
            return "front_to_back"
        if o.paraboloids:
            return "given"
        return "front_to_back" if o.reverse_painter else "pool"

    # -- output --------------------------------------------------------------------------------
    def eye_texture(self, eye: int) -> moderngl.Texture:
        return self.gbuf.eye_color[eye]

    def read_eye(self, eye: int) -> np.ndarray:
        """HxWx4 uint8 of the final image of ``eye``, row 0 = top."""
        w, h = self.eye_size
        raw = self.gbuf.eye_color[eye].read()
        return np.frombuffer(raw, np.uint8).reshape(h, w, 4)[::-1].copy()

    def read_depth(self, eye: int) -> np.ndarray:
        """HxW float32 reverse-Z depth of the g-buffer for ``eye`` (0 = background), row 0 = top."""
        w, h = self.eye_size
        raw = np.frombuffer(self.gbuf.depth.read(), np.float32).reshape(h, self.gbuf.eyes * w)
        return raw[::-1, eye * w : (eye + 1) * w].copy()

    def release(self) -> None:
        self.overlay.release()
        self.hud.release()
        self.passes.release()
        self.hidden_area.release()
        if self.gbuf is not None:
            self.gbuf.release()
        self.store.release()
        self.point_pass.release()
