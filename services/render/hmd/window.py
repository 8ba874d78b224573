"""The desktop backends' window: a glfw window with an OpenGL 4.5 core context, and key names.

Shared by the mono desktop view (:mod:`desktop`) and the side-by-side stereo check
(:mod:`desktop_stereo`). A display that does not answer, or a GL that cannot give 4.5, is one
sentence (:class:`~services.render.hmd.HMDUnavailable`), never a traceback.
"""

from __future__ import annotations

import os
import warnings

from services.render.hmd import HMDUnavailable


def open_window(title: str, size: tuple[int, int], resizable: bool):
    """``(glfw, window)`` with the window's context current; swap interval 0 (the clock is the HMD's)."""
    import glfw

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
    glfw.window_hint(glfw.RESIZABLE, glfw.TRUE if resizable else glfw.FALSE)
    window = glfw.create_window(int(size[0]), int(size[1]), title, None, None)
    if not window:
        glfw.terminate()
        raise HMDUnavailable(
            f"the desktop HMD cannot open an OpenGL 4.5 window on display {display}; use --hmd simulated."
        )
    glfw.make_context_current(window)
    glfw.swap_interval(0)
    return glfw, window


def key_name(glfw, key: int, scancode: int) -> str:
    """The name interaction's bindings use: the printable character, or a word for the keys that
    have none (``escape``, ``home``, ``f1``, the arrows, ...), else the glfw key number."""
    special = {
        glfw.KEY_ESCAPE: "escape",
        glfw.KEY_HOME: "home",
        glfw.KEY_F1: "f1",
        glfw.KEY_LEFT: "left",
        glfw.KEY_RIGHT: "right",
        glfw.KEY_UP: "up",
        glfw.KEY_DOWN: "down",
        glfw.KEY_SPACE: "space",
        glfw.KEY_PAGE_UP: "page_up",
        glfw.KEY_PAGE_DOWN: "page_down",
        glfw.KEY_KP_ADD: "+",
        glfw.KEY_KP_SUBTRACT: "-",
    }
    if key in special:
        return special[key]
    return glfw.get_key_name(key, scancode) or str(key)


def make_context(require: int = 450):
    """The window's GL context (render uses it instead of a headless EGL one)."""
    import moderngl

    return moderngl.create_context(require=require)
