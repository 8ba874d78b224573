"""The measuring overlay (paper Fig. 1): a marker on every picked point, a line per measurement,
its distance as a label at the line's midpoint (:mod:`labels`).

Drawn after the post chain into the final double-width image (so EDL, SSAO and blur never smear
it) and before present, in both eyes. Markers are discs of a fixed pixel size with a dark ring;
lines are GL_LINES in a colour per measurement. Both test against the g-buffer depth in the
shader with a small relative bias (``shaders/overlay.glsl``): nearer points hide a marker, its own
point never does.

Precision: the points are kept in float64 scene coordinates (the render service turns each
cloud's float64 world coordinates into the scene through the cloud's model matrix); per frame
and eye they go through that eye's float64 view matrix on the CPU, and only the eye-space result
(a number of the size of the distance to the eye) is uploaded as float32 - the same rule as the
node origins of :mod:`frame`. The per-frame cost is one small numpy product per eye and at most
four draws; an empty overlay costs nothing.
"""

from __future__ import annotations

from collections.abc import Sequence

import moderngl
import numpy as np

from .labels import Labels
from .passes import set_uniform

MARKER_COLOR = (255, 0, 255)  # picked points: magenta, rare in scanned colours
#: one colour per measurement, in order (cycled)
LINE_COLORS = ((255, 214, 0), (0, 229, 255), (255, 128, 0), (118, 255, 3), (255, 64, 129), (255, 255, 255))
MARKER_PX = 11.0  # marker diameter in pixels
LINE_PX = 2.0  # line width where the GL honours it (core: may stay 1)
DEPTH_BIAS = 0.03  # relative distance: the scene may be this much nearer
HIDDEN_ALPHA = 0.35  # opacity of a line's hidden parts
POINTER_COLOR = (90, 190, 255)  # controller pointer rays
POINTER_LENGTH = 200.0  # scene units a pointer ray is drawn for (behind surfaces: faint)
_STRIDE = 7 * 4  # vec3 position + vec4 colour, float32


class OverlayPass:
    def __init__(self, ctx: moderngl.Context, programs):
        self.ctx = ctx
        self.programs = programs
        self.points = np.zeros((0, 3), np.float64)  # scene, float64
        self.segments = np.zeros((0, 2), np.int64)  # indices into points
        self.point_colors = np.zeros((0, 4), np.float32)
        self.segment_colors = np.zeros((0, 4), np.float32)
        self._keep = np.zeros(0, bool)
        self.pointers = np.zeros((0, 2, 3), np.float64)  # (k, start/end, xyz) scene, float64
        self._cap = 0
        self._buf = None
        self._vaos = None
        self.labels = Labels(ctx, programs)

    def __len__(self) -> int:
        return len(self.points) + len(self.pointers)

    @property
    def marker_prog(self) -> moderngl.Program:
        """Compiled on the first frame with something to draw: an overlay that stays empty (or is
        off) compiles nothing."""
        return self.programs.get("overlay", {"MARKER": True})

    @property
    def line_prog(self) -> moderngl.Program:
        return self.programs.get("overlay", {})

    def set_pointers(self, rays, length: float = POINTER_LENGTH) -> None:
        """Controller pointer rays, each (origin xyz, direction xyz) in scene coordinates (float64),
        drawn as lines of ``length``: where one passes behind the data it turns faint, so the
        user sees where it meets the surface before pulling the trigger. Non-finite or
        direction-less rays are left out."""
        segs = []
        for ray in rays:
            r = np.asarray(ray, np.float64).reshape(-1)
            if r.shape != (6,) or not np.isfinite(r).all():
                continue
            d = r[3:] / (np.linalg.norm(r[3:]) or np.nan)
            if np.isfinite(d).all():
                segs.append((r[:3], r[:3] + length * d))
        self.pointers = np.asarray(segs, np.float64).reshape(-1, 2, 3)

    def set(self, points, segments=(), point_colors=None, segment_colors=None, labels=None) -> None:
        """Replace the overlay: ``points`` (n, 3) float64 scene coordinates, ``segments`` (m, 2)
        indices of the points a measurement joins, ``labels`` one text per segment (drawn at its
        midpoint; :mod:`labels`) or None; colours (0..255 rgb) default to MARKER_COLOR and
        LINE_COLORS in order."""
        p = np.asarray(points, np.float64).reshape(-1, 3)
        s = np.asarray(segments, np.int64).reshape(-1, 2)
        if len(s) and (s.min() < 0 or s.max() >= len(p)):
            raise ValueError("overlay segments must index the overlay's points.")
        texts = [] if labels is None else [str(t) for t in labels]
        if labels is not None and len(texts) != len(s):
            raise ValueError(f"overlay labels: {len(texts)} for {len(s)} measurements.")
        keep = np.isfinite(p).all(axis=1)
        if not keep.all():  # a non-finite point is dropped, with its lines
            ok = keep[s].all(axis=1)
            s = s[ok]
            texts = [t for t, k in zip(texts, ok) if k]
        self.points, self.segments = p, s
        self.point_colors = _rgba(point_colors, len(p), [MARKER_COLOR])
        self.segment_colors = _rgba(segment_colors, len(s), LINE_COLORS)
        self._keep = keep
        if texts:
            self.labels.set((p[s[:, 0]] + p[s[:, 1]]) / 2, texts)
        else:
            self.labels.set(np.zeros((0, 3)), [])

    def _ensure(self, vertices: int) -> None:
        if self._buf is not None and vertices <= self._cap:
            return
        self.release()
        self._cap = max(64, 1 << int(np.ceil(np.log2(max(vertices, 1)))))
        self._buf = self.ctx.buffer(reserve=self._cap * _STRIDE)
        self._vaos = tuple(
            self.ctx.vertex_array(prog, [(self._buf, "3f 4f", "in_pos", "in_color")])
            for prog in (self.marker_prog, self.line_prog)
        )

    def vertices(self, view: np.ndarray) -> np.ndarray:
        """(markers + 2 * (lines + pointers), 7) float32 of one eye: eye-space positions (float64
        on the CPU, cast at the end) and colours; the markers come first."""
        v = np.asarray(view, np.float64).reshape(4, 4)
        eye = self.points @ v[:3, :3].T + v[:3, 3]  # float64: scene -> eye, no jitter
        n_m, n_l = int(self._keep.sum()), 2 * len(self.segments)
        out = np.empty((n_m + n_l + 2 * len(self.pointers), 7), np.float32)
        out[:n_m, :3] = eye[self._keep]
        out[:n_m, 3:] = self.point_colors[self._keep]
        if n_l:
            out[n_m : n_m + n_l, :3] = eye[self.segments.ravel()]
            out[n_m : n_m + n_l, 3:] = np.repeat(self.segment_colors, 2, axis=0)
        if len(self.pointers):
            out[n_m + n_l :, :3] = self.pointers.reshape(-1, 3) @ v[:3, :3].T + v[:3, 3]
            out[n_m + n_l :, 3:] = (*np.asarray(POINTER_COLOR) / 255.0, 1.0)
        return out

    def draw(self, target: moderngl.Framebuffer, depth: moderngl.Texture, eyes: Sequence, eye_size) -> None:
        """Lines and pointers, labels, then markers (a marker stays visible over a label near it)
        of every eye into ``target`` (the final double-width image)."""
        if not len(self):
            return
        ctx = self.ctx
        w, h = eye_size
        per_eye = [self.vertices(e.view) for e in eyes]
        n = len(per_eye[0])
        n_m = int(self._keep.sum())
        self._ensure(n * len(eyes))
        self._buf.orphan()
        self._buf.write(np.concatenate(per_eye).tobytes())
        ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        ctx.enable(moderngl.BLEND | moderngl.PROGRAM_POINT_SIZE)
        ctx.blend_func = moderngl.SRC_ALPHA, moderngl.ONE_MINUS_SRC_ALPHA
        target.use()
        depth.use(0)
        for prog in (self.marker_prog, self.line_prog):
            set_uniform(prog, "u_depth", 0)
            set_uniform(prog, "u_eye_size", (float(w), float(h)))
            set_uniform(prog, "u_bias", DEPTH_BIAS)
            set_uniform(prog, "u_size", MARKER_PX)
            set_uniform(prog, "u_hidden_alpha", HIDDEN_ALPHA)
        ctx.line_width = LINE_PX
        self._each_eye(target, eyes, eye_size, self.line_prog, self._vaos[1], moderngl.LINES, n_m, n - n_m, n)
        ctx.line_width = 1.0
        self.labels.draw(target, eyes, eye_size)  # over the lines, under the markers
        ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        ctx.enable(moderngl.BLEND | moderngl.PROGRAM_POINT_SIZE)
        ctx.blend_func = moderngl.SRC_ALPHA, moderngl.ONE_MINUS_SRC_ALPHA
        depth.use(0)
        self._each_eye(target, eyes, eye_size, self.marker_prog, self._vaos[0], moderngl.POINTS, 0, n_m, n)
        target.scissor = None
        ctx.disable(moderngl.BLEND)
        ctx.enable(moderngl.DEPTH_TEST)

    @staticmethod
    def _each_eye(target, eyes, eye_size, prog, vao, mode, first, count, per_eye) -> None:
        """``count`` vertices from ``first`` of every eye's block, in that eye's half."""
        w, h = eye_size
        if not count:
            return
        for e, eye in enumerate(eyes):
            target.viewport = target.scissor = (e * w, 0, w, h)
            set_uniform(prog, "u_proj", np.asarray(eye.proj, np.float64).T.astype(np.float32).tobytes())  # column-major
            set_uniform(prog, "u_eye_x0", float(e * w))
            vao.render(mode, vertices=count, first=e * per_eye + first)

    def release(self) -> None:
        self.labels.release()
        for vao in self._vaos or ():
            vao.release()
        if self._buf is not None:
            self._buf.release()
        self._buf = self._vaos = None
        self._cap = 0


def _rgba(colors, n: int, cycle) -> np.ndarray:
    if colors is None:
        c = np.asarray([cycle[i % len(cycle)] for i in range(n)], np.float64).reshape(-1, 3)
    else:
        c = np.asarray(colors, np.float64).reshape(-1, 3)
        if len(c) != n:
            raise ValueError(f"overlay colours: {len(c)} for {n} items.")
    out = np.ones((n, 4), np.float32)
    out[:, :3] = c / 255.0
    return out
