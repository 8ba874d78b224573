import ctypes
import ctypes.util

import pytest


def _egl_unbind() -> None:
    """Leave no EGL context current on this thread: a later test (the desktop HMD's GLX window in
    the same process) otherwise fails glXMakeCurrent with BadAccess and Xlib exits the process."""
    name = ctypes.util.find_library("EGL")
    if not name:
        return
    egl = ctypes.CDLL(name)
    egl.eglGetCurrentDisplay.restype = ctypes.c_void_p
    egl.eglMakeCurrent.argtypes = [ctypes.c_void_p] * 4
    dpy = egl.eglGetCurrentDisplay()
    if dpy:
        egl.eglMakeCurrent(dpy, None, None, None)


@pytest.fixture(scope="module")
def gl_ctx():
    moderngl = pytest.importorskip("moderngl")
    try:
        ctx = moderngl.create_standalone_context(backend="egl", require=450)
    except Exception as exc:  # no EGL / GL 4.5 on this machine
        pytest.skip(f"no headless OpenGL 4.5 context: {exc}")
    yield ctx
    ctx.release()
    _egl_unbind()
