"""Real EGL rendering on llvmpipe: a session context and small scenes built from slot bytes."""

from __future__ import annotations

import numpy as np
import pytest

from protocol.config import techniques_off
from protocol.point_layout import SlotLayout
from tests.shaders.conftest import _egl_unbind

EYE = (128, 128)


@pytest.fixture(scope="module")
def gl_ctx():
    moderngl = pytest.importorskip("moderngl")
    try:
        ctx = moderngl.create_standalone_context(backend="egl", require=450)
    except Exception as exc:  # no EGL / GL 4.5 here
        pytest.skip(f"no headless OpenGL 4.5 context: {exc}")
    yield ctx
    ctx.release()
    _egl_unbind()  # a GLX window later in the same run (desktop HMD tests) must be able to bind


def slot_bytes(layout: str, pos: np.ndarray, attr: np.ndarray | None) -> bytearray:
    """A node exactly as the loader writes it into a shared-memory slot."""
    n = len(pos)
    sl = SlotLayout(layout, n)
    buf = bytearray(sl.nbytes)
    buf[: n * 12] = np.ascontiguousarray(pos, np.float32).tobytes()
    if attr is not None:
        raw = np.ascontiguousarray(attr).tobytes()
        buf[sl.position_bytes : sl.position_bytes + len(raw)] = raw
    return buf


def grid(nx: int, ny: int, w: float, h: float, z: float = 0.0) -> np.ndarray:
    """A regular grid of points (nx * ny) spanning w x h around the origin at height z."""
    xs, ys = np.meshgrid(np.linspace(-w / 2, w / 2, nx), np.linspace(-h / 2, h / 2, ny))
    return np.c_[xs.ravel(), ys.ravel(), np.full(xs.size, z)].astype(np.float32)


def rgba(n: int, color) -> np.ndarray:
    out = np.empty((n, 4), np.uint8)
    out[:] = tuple(color) + (255,) if len(color) == 3 else color
    return out


def base_config(**kw) -> dict:
    return techniques_off(**{"reverse_painter": True, "point_size_px": 3.0, **kw})


def eyes(view=None, near: float = 0.1, hidden=None, n: int = 2):
    from services.render.pipeline import perspective
    from services.render.point_renderer import EyeView

    view = np.eye(4) if view is None else view
    proj = perspective(-1.0, 1.0, -1.0, 1.0, near)
    return [EyeView(view, proj, hidden) for _ in range(n)]


def add_plane(
    pipe, key, color=(255, 0, 0), z=-10.0, size=10.0, n=120, origin_xy=(0.0, 0.0), depth=0, layout="rgba8", attr=None
):
    """A fronto-parallel plane of n x n points facing the eye (view = identity, eye at origin)."""
    pos = grid(n, n, size, size)
    if attr is None and layout == "rgba8":
        attr = rgba(len(pos), color)
    ok = pipe.upload(
        key,
        layout,
        len(pos),
        slot_bytes(layout, pos, attr),
        np.array([origin_xy[0], origin_xy[1], z]),
        np.eye(4),
        depth,
        "rgb",
    )
    assert ok
    return len(pos)
