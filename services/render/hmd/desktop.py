"""The desktop view (``--hmd desktop``): one perspective camera filling a resizable window.

What a desktop point-cloud viewer (Potree, CloudCompare) looks like: no lens mask, no second eye,
the image at the window's own resolution (it follows a resize from the next frame on), the same
pipeline, LoD selection and dynamic budget as a headset. The head is the simulated one (a pose
the API sets, a head path, the 90 Hz clock); the user moves the viewer through the rig, as in VR.

Input is published as events for the interaction service, which turns them into rig moves and
picks (:mod:`services.interaction.bindings`, :mod:`services.interaction.navigation`): keys as
``key`` events (press 1, release 0); the fly keys (W A S D R F) while held as one ``fly`` event a
frame, ``[right, forward, up, seconds]``; mouse buttons as ``button`` events ``orbit`` (left) and
``pan`` (right, middle) with ``[pressed, x, y]``; drags as ``drag`` events ``[dx, dy, x, y]``;
the wheel as ``scroll`` ``zoom`` ``[steps, x, y]``; a double click as ``click`` ``pick`` ``[x, y]``.
Cursor positions are pixels of the image, from its top left corner.
"""

from __future__ import annotations

import math
import time

import numpy as np

from services.render.hmd.optics import projection
from services.render.hmd.simulated import SimulatedHMD
from services.render.hmd.window import key_name, make_context, open_window

WINDOW = (1280, 800)  # the size the window opens at
VFOV_DEG = 60.0  # vertical field of view; the horizontal one follows the window's aspect
DOUBLE_CLICK_S = 0.35
DOUBLE_CLICK_PX = 4.0
#: held keys -> (right, forward, up) of the flight
FLY_KEYS = {"w": (0, 1, 0), "s": (0, -1, 0), "a": (-1, 0, 0), "d": (1, 0, 0), "r": (0, 0, 1), "f": (0, 0, -1)}
BUTTONS = {0: "orbit", 1: "pan", 2: "pan"}  # glfw's left, right, middle


def tangents_for(size: tuple[int, int], vfov_deg: float = VFOV_DEG) -> tuple[float, float, float, float]:
    """(left, right, bottom, top) tangents of a symmetric frustum with this vertical field of view."""
    t = math.tan(math.radians(vfov_deg) / 2.0)
    r = t * size[0] / max(size[1], 1)
    return (-r, r, -t, t)


class DesktopHMD(SimulatedHMD):
    kind = "desktop"
    eye_count = 1
    has_window = True

    def __init__(self, *, scene: dict, window: tuple[int, int] = WINDOW, path: str | None = None, speed: float = 1.0):
        super().__init__(scale=1.0, scene=scene, path=path, speed=speed)
        self.glfw, self.window = open_window("pcvr", window, resizable=True)
        glfw = self.glfw
        self.size = self._framebuffer_size() or (int(window[0]), int(window[1]))
        self._events: list = []
        self._held: dict[str, tuple] = {}
        self._buttons: set[str] = set()
        self._cursor = self._cursor_px()
        self._drag = [0.0, 0.0]  # cursor travel with a button held, since the last frame
        self._last_poll = time.monotonic()
        self._last_click = (-math.inf, 0.0, 0.0)
        self._fbo = None
        self._scroll = 0.0
        glfw.set_key_callback(self.window, self._on_key)
        glfw.set_mouse_button_callback(self.window, self._on_button)
        glfw.set_scroll_callback(self.window, self._on_scroll)
        glfw.set_cursor_pos_callback(self.window, self._on_cursor)

    def make_context(self):
        return make_context()

    # ---- the camera -------------------------------------------------------------------------------
    def eye_to_head(self, eye: int) -> np.ndarray:
        return np.eye(4)

    def tangents(self, eye: int) -> tuple:
        return tangents_for(self.size)

    def projection(self, eye: int) -> np.ndarray:
        return projection(self.tangents(eye))

    def hidden_mesh(self, eye: int) -> None:
        return None

    # ---- input ------------------------------------------------------------------------------------
    def _framebuffer_size(self) -> tuple[int, int] | None:
        w, h = self.glfw.get_framebuffer_size(self.window)
        return (int(w), int(h)) if w > 0 and h > 0 else None  # minimised: keep the last size

    def _cursor_px(self, at=None) -> tuple[float, float]:
        """The cursor in image pixels (the framebuffer's, which differ from screen units on HiDPI)."""
        x, y = at if at is not None else self.glfw.get_cursor_pos(self.window)
        ww, wh = self.glfw.get_window_size(self.window)
        sx = self.size[0] / ww if ww else 1.0
        sy = self.size[1] / wh if wh else 1.0
        return float(x * sx), float(y * sy)

    def _on_key(self, window, key, scancode, action, mods):
        glfw = self.glfw
        if action == glfw.REPEAT:
            return
        name = key_name(glfw, key, scancode)
        if name in FLY_KEYS:
            if action == glfw.PRESS:
                self._held[name] = FLY_KEYS[name]
            else:
                self._held.pop(name, None)
            return
        self._events.append(("keyboard", "key", name, [float(action == glfw.PRESS)]))

    def _on_button(self, window, button, action, mods):
        what = BUTTONS.get(button)
        if what is None:
            return
        pressed = action == self.glfw.PRESS
        x, y = self._cursor  # where the pointer was at this event, not at the poll
        self._flush_drag(out=self._events)
        if pressed:
            self._buttons.add(what)
        else:
            self._buttons.discard(what)
        self._events.append(("mouse", "button", what, [float(pressed), x, y]))
        if button == 0 and pressed:
            t, x0, y0 = self._last_click
            now = time.monotonic()
            if now - t <= DOUBLE_CLICK_S and math.hypot(x - x0, y - y0) <= DOUBLE_CLICK_PX:
                self._events.append(("mouse", "click", "pick", [x, y]))
                self._last_click = (-math.inf, 0.0, 0.0)
            else:
                self._last_click = (now, x, y)

    def _on_cursor(self, window, x, y):
        px = self._cursor_px((x, y))
        if self._buttons:
            self._drag[0] += px[0] - self._cursor[0]
            self._drag[1] += px[1] - self._cursor[1]
        self._cursor = px

    def _flush_drag(self, out: list) -> None:
        """The travel since the last drag event as one ``drag`` event (before a button changes)."""
        dx, dy = self._drag
        if (dx or dy) and self._buttons:
            x, y = self._cursor
            out.append(("mouse", "drag", "orbit" if "orbit" in self._buttons else "pan", [dx, dy, x, y]))
        self._drag = [0.0, 0.0]

    def _on_scroll(self, window, dx, dy):
        self._scroll += float(dy)  # one event a frame, however many steps the wheel sent

    def poll_input(self) -> list:
        glfw = self.glfw
        glfw.poll_events()
        self.size = self._framebuffer_size() or self.size
        now = time.monotonic()
        dt, self._last_poll = min(now - self._last_poll, 0.25), now
        if glfw.window_should_close(self.window):
            glfw.set_window_should_close(self.window, False)
            self._events.append(("keyboard", "key", "quit", [1.0]))
        self._flush_drag(out=self._events)
        x, y = self._cursor
        if self._scroll:
            self._events.append(("mouse", "scroll", "zoom", [self._scroll, x, y]))
            self._scroll = 0.0
        if self._held:
            move = np.sum(list(self._held.values()), axis=0, dtype=np.float64)
            self._events.append(("keyboard", "fly", "move", [*map(float, move), dt]))
        out, self._events = self._events, []
        return out

    # ---- output -----------------------------------------------------------------------------------
    def submit(self, pipeline, ctx) -> None:
        """The view into the window (a blit of its texture), then the swap."""
        tex = pipeline.eye_texture(0)
        if self._fbo is None or self._fbo[0] != tex.glo:
            if self._fbo is not None:
                self._fbo[1].release()
            self._fbo = (tex.glo, ctx.framebuffer(color_attachments=[tex]))
        w, h = tex.size
        ctx.screen.viewport = (0, 0, w, h)
        ctx.copy_framebuffer(ctx.screen, self._fbo[1])
        self.glfw.swap_buffers(self.window)

    def close(self) -> None:
        self.glfw.terminate()
