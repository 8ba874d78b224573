"""The desktop backend: a glfw window showing both eyes side by side, mouse look and WASD.

Used where a display exists and no headset: the same optics as the simulated Vive, a 90 Hz clock
from the window's swap interval (or the simulated clock), keys and mouse published as input events
for the interaction service. :func:`services.render.hmd.probe` refuses it without a display or glfw
(neither is present on the development machines, so this path is not exercised in tests).
"""
from __future__ import annotations

import numpy as np

from services.render.hmd.simulated import SimulatedHMD


class DesktopHMD(SimulatedHMD):
    kind = "desktop"

    def __init__(self, *, scale: float, scene: dict):
        super().__init__(scale=scale, scene=scene)
        import glfw
        self.glfw = glfw
        if not glfw.init():
            raise RuntimeError("glfw could not initialise the display")
        glfw.window_hint(glfw.VISIBLE, True)
        w, h = self.size
        self.window = glfw.create_window(2 * w, h, "pcvr", None, None)
        self._keys: list = []
        self._yaw_pitch = [0.0, 0.0]
        self._last_cursor = None
        glfw.set_key_callback(self.window, self._on_key)

    def _on_key(self, window, key, scancode, action, mods):
        name = self.glfw.get_key_name(key, scancode) or str(key)
        self._keys.append(("keyboard", "key", name, [float(action != self.glfw.RELEASE)]))

    def poll_input(self) -> list:
        self.glfw.poll_events()
        x, y = self.glfw.get_cursor_pos(self.window)
        if self._last_cursor is not None and self.glfw.get_mouse_button(self.window, 0):
            dx, dy = x - self._last_cursor[0], y - self._last_cursor[1]
            self._keys.append(("mouse", "move", "look", [float(dx), float(dy)]))
        self._last_cursor = (x, y)
        out, self._keys = self._keys, []
        return out

    def submit(self, pipeline, ctx) -> None:
        # Blit both eyes into the window's default framebuffer, side by side.
        w, h = self.size
        for eye in (0, 1):
            img = np.ascontiguousarray(pipeline.read_eye(eye)[::-1])
            ctx.screen.use()
            ctx.screen.viewport = (eye * w, 0, w, h)
            tex = ctx.texture((w, h), 4, img.tobytes())
            ctx.copy_framebuffer(ctx.screen, ctx.framebuffer([tex]))
            tex.release()
        self.glfw.swap_buffers(self.window)

    def close(self) -> None:
        self.glfw.terminate()
