"""The stereo check on the desktop (``--hmd desktop-stereo``): both eyes of the simulated Vive
side by side in a window, each inside its lens mask, as the headset would get them.

For checking what a headset sees (disparity, the hidden-area mask, single-pass stereo) without
one: the same optics as the simulated Vive, its 90 Hz clock, keys and mouse drags published as
input events for the interaction service. The desktop viewer people use is :mod:`desktop` (one
perspective camera filling a resizable window).
"""

from __future__ import annotations

from services.render.hmd.simulated import SimulatedHMD
from services.render.hmd.window import key_name, make_context, open_window


class DesktopStereoHMD(SimulatedHMD):
    kind = "desktop-stereo"
    has_window = True

    def __init__(self, *, scale: float, scene: dict):
        super().__init__(scale=scale, scene=scene)
        w, h = self.size
        self.glfw, self.window = open_window("pcvr (left | right eye)", (2 * w, h), resizable=False)
        self._keys: list = []
        self._last_cursor = None
        self._vao = None
        self.glfw.set_key_callback(self.window, self._on_key)

    def make_context(self):
        return make_context()

    def _on_key(self, window, key, scancode, action, mods):
        if action == self.glfw.REPEAT:
            return
        self._keys.append(("keyboard", "key", key_name(self.glfw, key, scancode), [float(action == self.glfw.PRESS)]))

    def poll_input(self) -> list:
        self.glfw.poll_events()
        if self.glfw.window_should_close(self.window):
            self.glfw.set_window_should_close(self.window, False)
            self._keys.append(("keyboard", "key", "quit", [1.0]))
        x, y = self.glfw.get_cursor_pos(self.window)
        if self._last_cursor is not None and self.glfw.get_mouse_button(self.window, 0):
            self._keys.append(
                ("mouse", "move", "look", [float(x - self._last_cursor[0]), float(y - self._last_cursor[1])])
            )
        self._last_cursor = (x, y)
        out, self._keys = self._keys, []
        return out

    def submit(self, pipeline, ctx) -> None:
        """Both eyes side by side in the window: one full-screen triangle per eye, sampling its texture."""
        import moderngl

        if self._vao is None:
            prog = ctx.program(
                vertex_shader="#version 450\nout vec2 uv;\nvoid main() { vec2 p = vec2((gl_VertexID << 1) & 2, "
                "gl_VertexID & 2); uv = p; gl_Position = vec4(p * 2.0 - 1.0, 0.0, 1.0); }\n",
                fragment_shader="#version 450\nuniform sampler2D tex;\nin vec2 uv;\nout vec4 color;\n"
                "void main() { color = vec4(texture(tex, uv).rgb, 1.0); }\n",
            )
            self._vao = ctx.vertex_array(prog, [])
        w, h = self.size
        ctx.screen.use()
        ctx.disable(moderngl.DEPTH_TEST)
        for eye in (0, 1):
            ctx.viewport = (eye * w, 0, w, h)
            pipeline.eye_texture(eye).use(0)
            self._vao.render(moderngl.TRIANGLES, vertices=3)
        self.glfw.swap_buffers(self.window)

    def close(self) -> None:
        self.glfw.terminate()
