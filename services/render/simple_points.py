"""A bare GL_POINTS pass, the :class:`~services.render.point_renderer.PointRenderer` that run
option ``pipeline=simple`` selects: it isolates the runtime's own costs (sockets, shared memory,
residency, the frame loop) from the multi-pass pipeline's, and tests the runtime without it.

What it does: one vertex buffer pair per node (float32 positions relative to the node origin and
the packed attribute, copied unchanged from the shared-memory slot), per-eye framebuffers, the
hidden-area mesh drawn first at the near plane (so masked fragments fail the depth test early),
nodes drawn in the order given (lod sends them front to back) with a per-node point size. The
model-view matrix is composed in float64 on the CPU (view @ model @ translate(origin)) and only
then cast to float32: the GPU never sees a UTM-sized number.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import moderngl
import numpy as np

from services.render.point_renderer import EyeView, NodeDraw, NodeDraws

_VS = """
#version 450
uniform mat4 mvp;
uniform vec4 zrow;          // scene z = dot(zrow.xyz, p) + zrow.w
uniform float size;
uniform vec2 zrange;
uniform int mode;           // 0 rgba8, 1 classification, 2 intensity, 3 returns, 4 elevation, 5 level
uniform float level;
in vec3 in_pos;
#ifdef HAS_ATTR
in ATTR_T in_attr;
#endif
out vec3 v_col;
vec3 ramp(float t) { t = clamp(t, 0.0, 1.0); return vec3(smoothstep(0.3, 0.9, t), sin(3.14159 * t), 1.0 - smoothstep(0.1, 0.6, t)); }
void main() {
    gl_Position = mvp * vec4(in_pos, 1.0);
    gl_PointSize = size;
    float z = dot(zrow.xyz, in_pos) + zrow.w;
    v_col = ramp((z - zrange.x) / max(zrange.y - zrange.x, 1e-6));
#if MODE == 0
    v_col = in_attr.rgb;
#elif MODE == 1
    uint c = in_attr; v_col = c == 2u ? vec3(0.6, 0.45, 0.3) : (c >= 3u && c <= 5u) ? vec3(0.2, 0.7, 0.2) : c == 6u ? vec3(0.8, 0.3, 0.25) : c == 9u ? vec3(0.2, 0.4, 0.9) : vec3(0.6);
#elif MODE == 2
    v_col = vec3(sqrt(clamp(float(in_attr) / 4096.0, 0.0, 1.0)));
#elif MODE == 3
    v_col = ramp(float(in_attr.x) / max(float(in_attr.y), 1.0));
#endif
    if (mode == 5) v_col = ramp(level / 12.0);
}
"""

_FS = """
#version 450
uniform bool round_points;
in vec3 v_col;
out vec4 f_color;
void main() {
    if (round_points && length(gl_PointCoord - 0.5) > 0.5) discard;
    f_color = vec4(v_col, 1.0);
}
"""

_MASK_VS = "#version 450\nin vec2 in_ndc;\nvoid main() { gl_Position = vec4(in_ndc, -1.0, 1.0); }\n"
_MASK_FS = "#version 450\nout vec4 f_color;\nvoid main() { f_color = vec4(0.0, 0.0, 0.0, 1.0); }\n"

#: layout -> (GLSL type, moderngl buffer format, colour mode)
_ATTR = {
    "rgba8": ("vec4", "4f1", 0),
    "u8": ("uint", "u1", 1),
    "u16": ("uint", "u2", 2),
    "u8x2": ("uvec2", "2u1", 3),
    "none": (None, None, 4),
}


def _translate(v) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = v
    return m


class SimplePointPass:
    name = "simple_points"

    def __init__(self, ctx: moderngl.Context, eye_size: tuple[int, int], config: dict, capacity_points: int):
        self.ctx = ctx
        self.size = tuple(int(v) for v in eye_size)
        self.capacity = int(capacity_points)
        self.config = dict(config)
        self.nodes: dict[int, dict] = {}
        self.points = 0
        self.zrange = (0.0, 1.0)
        self.programs = {}
        for layout, (glsl, _fmt, _mode) in _ATTR.items():
            head = f"#version 450\n#define MODE {_mode}\n" + (
                f"#define HAS_ATTR\n#define ATTR_T {glsl}\n" if glsl else ""
            )
            self.programs[layout] = ctx.program(vertex_shader=head + _VS.split("\n", 2)[2], fragment_shader=_FS)
        self.mask_prog = ctx.program(vertex_shader=_MASK_VS, fragment_shader=_MASK_FS)
        self.color, self.depth, self.fbo = [], [], []
        self.resize(self.size)
        self._mask_vao: dict[int, tuple] = {}

    @property
    def eye_size(self) -> tuple[int, int]:
        return self.size

    def resize(self, eye_size: tuple[int, int], eyes: int | None = None) -> None:
        """Per-eye targets of a new size (a resized window), from the next frame on."""
        for obj in (*self.fbo, *self.color, *self.depth):
            obj.release()
        self.size = tuple(int(v) for v in eye_size)
        ctx = self.ctx
        self.color = [ctx.texture(self.size, 4) for _ in (0, 1)]
        self.depth = [ctx.depth_renderbuffer(self.size) for _ in (0, 1)]
        self.fbo = [ctx.framebuffer([c], d) for c, d in zip(self.color, self.depth)]

    def configure(self, config: dict) -> list[str]:
        self.config.update(config)
        lo, hi = self.config.get("elevation.min"), self.config.get("elevation.max")
        if lo is not None and hi is not None and lo == lo and hi == hi:
            self.zrange = (float(lo), float(hi))
        return ["simple_points: only hidden_mesh, round_points, point sizes and colour schemes apply"]

    def set_zrange(self, lo: float, hi: float) -> None:
        """The elevation ramp's ends (the scene's box) where the config leaves them automatic."""
        self.zrange = (float(lo), float(hi))

    def upload(self, key, layout, count, data, origin, model, depth, color_scheme) -> bool:
        if key in self.nodes:
            self.evict(key)
        if self.points + count > self.capacity:
            return False
        glsl, fmt, mode = _ATTR[layout]
        mv = memoryview(data)
        pos_bytes = (count * 12 + 15) // 16 * 16
        vbo = self.ctx.buffer(mv[: count * 12])
        content = [(vbo, "3f", "in_pos")]
        bufs = [vbo]
        if glsl:
            item = {"rgba8": 4, "u8": 1, "u16": 2, "u8x2": 2}[layout]
            abo = self.ctx.buffer(mv[pos_bytes : pos_bytes + count * item])
            content.append((abo, fmt, "in_attr"))
            bufs.append(abo)
        vao = self.ctx.vertex_array(self.programs[layout], content)
        self.nodes[key] = {
            "vao": vao,
            "bufs": bufs,
            "count": int(count),
            "layout": layout,
            "mode": mode,
            "origin": np.asarray(origin, np.float64),
            "model": np.asarray(model, np.float64),
            "depth": int(depth),
            "scheme": color_scheme,
        }
        self.points += int(count)
        return True

    def evict(self, key) -> None:
        n = self.nodes.pop(key, None)
        if n is None:
            return
        n["vao"].release()
        for b in n["bufs"]:
            b.release()
        self.points -= n["count"]

    def pool_stats(self) -> dict:
        """A buffer per node: any node fits while the point total does (``largest_free`` None)."""
        return {
            "nodes": len(self.nodes),
            "points": self.points,
            "free_points": self.capacity - self.points,
            "largest_free": None,
            "capacity": self.capacity,
        }

    def eye_projection(self, tangents, gl_projection: np.ndarray) -> np.ndarray:
        """The HMD's own OpenGL projection (depth test less, cleared to 1)."""
        return gl_projection

    def set_model(self, cloud_keys, model) -> None:
        for k in cloud_keys:
            if k in self.nodes:
                self.nodes[k]["model"] = np.asarray(model, np.float64)

    def _mask(self, eye: int, mesh: np.ndarray):
        cached = self._mask_vao.get(eye)
        if cached is None or cached[0] is not mesh:
            buf = self.ctx.buffer(np.ascontiguousarray(mesh, np.float32).tobytes())
            cached = (mesh, self.ctx.vertex_array(self.mask_prog, [(buf, "2f", "in_ndc")]), len(mesh))
            self._mask_vao[eye] = cached
        return cached[1], cached[2]

    def render(self, eyes: Sequence[EyeView], draws: NodeDraws | Sequence[NodeDraw]) -> dict:
        t0 = time.perf_counter()
        dl = NodeDraws.of(draws)
        counts = dl.counts.tolist() if dl.counts is not None else [None] * len(dl.keys)
        items = list(zip(dl.keys.tolist(), dl.point_size_px.tolist(), counts))
        ctx = self.ctx
        ctx.enable(moderngl.DEPTH_TEST | moderngl.PROGRAM_POINT_SIZE)
        points = nodes = 0
        round_points = bool(self.config.get("round_points", True))
        # no gpu_ms: llvmpipe's timer queries are unreliable; render times the submit (finish)
        for e, eye in enumerate(eyes):
            fbo = self.fbo[e]
            fbo.use()
            fbo.clear(0.05, 0.05, 0.08, 1.0, depth=1.0)
            if eye.hidden_mesh is not None and self.config.get("hidden_mesh", True):
                vao, n = self._mask(e, eye.hidden_mesh)
                vao.render(moderngl.TRIANGLES, vertices=n)
            pv = np.asarray(eye.proj, np.float64) @ np.asarray(eye.view, np.float64)
            for key, size, count in items:
                node = self.nodes.get(key)
                if node is None:
                    continue
                local = node["model"] @ _translate(node["origin"])
                prog = self.programs[node["layout"]]
                prog["mvp"].write((pv @ local).T.astype(np.float32).tobytes())
                zr = local[2]
                for name, value in (
                    ("size", float(size)),
                    ("mode", node["mode"]),
                    ("zrange", self.zrange),
                    ("level", float(node["depth"])),
                    ("round_points", round_points),
                    ("zrow", (float(zr[0]), float(zr[1]), float(zr[2]), float(zr[3]))),
                ):
                    u = prog.get(name, None)
                    if u is not None:
                        u.value = value
                n = node["count"] if count is None else min(node["count"], max(int(count), 0))
                node["vao"].render(moderngl.POINTS, vertices=n)
                if e == 0:
                    points += n
                    nodes += 1
        return {"draw_ms": (time.perf_counter() - t0) * 1e3, "points": points, "nodes": nodes}

    def read_eye(self, eye: int) -> np.ndarray:
        """(H, W, 4) uint8, top row first."""
        w, h = self.size
        img = np.frombuffer(self.color[eye].read(), np.uint8).reshape(h, w, 4)
        return img[::-1].copy()

    def eye_texture(self, eye: int):
        return self.color[eye]

    def release(self) -> None:
        for k in list(self.nodes):
            self.evict(k)
