"""The desktop backend: a glfw window showing both eyes side by side, mouse look and WASD.

Used where a display exists and no headset: the same optics as the simulated Vive, a 90 Hz clock
from the window's swap interval (or the simulated clock), keys and mouse published as input events
for the interaction service. :func:`services.render.hmd.probe` refuses it without a display or glfw
(neither is present on the development machines, so this path is not exercised in tests).
"""

from __future__ import annotations

import os
import warnings

from services.render.hmd import HMDUnavailable
from services.render.hmd.simulated import SimulatedHMD


class DesktopHMD(SimulatedHMD):
    kind = "desktop"

    def __init__(self, *, scale: float, scene: dict):
        super().__init__(scale=scale, scene=scene)
        import glfw

        self.glfw = glfw
        display = os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY") or "?"
        try:
            with warnings.catch_warnings():  # glfw warns (or raises) GLFWError: the sentence below says it
                warnings.simplefilter("ignore")
                ok = glfw.init()
        except Exception:
            ok = False
        if not ok:
            raise HMDUnavailable(
                f"the desktop HMD cannot open display {display} (no display server answers there); use --hmd simulated."
            )
        glfw.window_hint(glfw.CONTEXT_VERSION_MAJOR, 4)
        glfw.window_hint(glfw.CONTEXT_VERSION_MINOR, 5)
        glfw.window_hint(glfw.OPENGL_PROFILE, glfw.OPENGL_CORE_PROFILE)
        w, h = self.size
        self.window = glfw.create_window(2 * w, h, "pcvr (left | right eye)", None, None)
        if not self.window:
            glfw.terminate()
            raise HMDUnavailable(
                f"the desktop HMD cannot open an OpenGL 4.5 window on display {display}; use --hmd simulated."
            )
        glfw.make_context_current(self.window)
        glfw.swap_interval(0)  # the 90 Hz clock is the simulated one
        self._keys: list = []
        self._last_cursor = None
        self._vao = None
        glfw.set_key_callback(self.window, self._on_key)

    def make_context(self):
        """The window's GL context (render uses it instead of a headless EGL one)."""
        import moderngl

        return moderngl.create_context(require=450)

    def _on_key(self, window, key, scancode, action, mods):
        if action == self.glfw.REPEAT:
            return
        name = "escape" if key == self.glfw.KEY_ESCAPE else (self.glfw.get_key_name(key, scancode) or str(key))
        self._keys.append(("keyboard", "key", name, [float(action == self.glfw.PRESS)]))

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
