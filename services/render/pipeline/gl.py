"""The few OpenGL entry points moderngl does not wrap, reached through ctypes.

moderngl has no ``glClipControl`` and its depth textures are 24-bit fixed point; reverse-Z needs
both (zero-to-one clip depth, a float depth buffer whose precision then peaks far away). The
functions are resolved with ``eglGetProcAddress`` / ``glXGetProcAddress`` for the context that is
current, which is the moderngl context the pipeline was given.
"""

from __future__ import annotations

import ctypes
import ctypes.util
from functools import cache

import moderngl

GL_TEXTURE_2D = 0x0DE1
GL_TEXTURE_2D_MULTISAMPLE = 0x9100
GL_DEPTH_COMPONENT = 0x1902
GL_DEPTH_COMPONENT32F = 0x8CAC
GL_FLOAT = 0x1406
GL_LOWER_LEFT = 0x8CA1
GL_ZERO_TO_ONE = 0x935F
GL_NEGATIVE_ONE_TO_ONE = 0x935E
GL_CLIP_DEPTH_MODE = 0x935D
GL_CLIP_DISTANCE0 = 0x3000
GL_TEXTURE_INTERNAL_FORMAT = 0x1003
GL_TRUE = 1

_c_uint, _c_int = ctypes.c_uint, ctypes.c_int


class GLUnavailable(RuntimeError):
    """The GL implementation lacks something the pipeline needs (one sentence)."""


@cache
def _loader():
    for lib, fn in (("EGL", "eglGetProcAddress"), ("GL", "glXGetProcAddress")):
        path = ctypes.util.find_library(lib) or {"EGL": "libEGL.so.1", "GL": "libGL.so.1"}[lib]
        try:
            dll = ctypes.CDLL(path)
            get = getattr(dll, fn)
        except (OSError, AttributeError):
            continue
        get.restype = ctypes.c_void_p
        get.argtypes = [ctypes.c_char_p]
        return get
    raise GLUnavailable("neither libEGL nor libGL could be loaded to resolve GL functions.")


@cache
def proc(name: str, *argtypes, restype=None):
    addr = _loader()(name.encode())
    if not addr:
        raise GLUnavailable(f"the GL implementation does not provide {name}.")
    return ctypes.CFUNCTYPE(restype, *argtypes)(addr)


def reverse_z(ctx: moderngl.Context) -> None:
    """Zero-to-one clip depth (glClipControl), depth test GREATER: reverse-Z with a float buffer."""
    proc("glClipControl", _c_uint, _c_uint)(GL_LOWER_LEFT, GL_ZERO_TO_ONE)
    ctx.depth_func = ">"


def clip_depth_mode() -> int:
    v = _c_int()
    proc("glGetIntegerv", _c_uint, ctypes.POINTER(_c_int))(GL_CLIP_DEPTH_MODE, ctypes.byref(v))
    return v.value


def depth32f(ctx: moderngl.Context, size: tuple[int, int], samples: int = 0) -> moderngl.Texture:
    """A moderngl depth texture re-specified as GL_DEPTH_COMPONENT32F (moderngl makes 24-bit ones).

    The texture is mutable (glTexImage2D), so redefining its level 0 before it is attached keeps
    moderngl's bookkeeping (size, depth flag) valid.
    """
    tex = ctx.depth_texture(size, samples=samples)
    bind = proc("glBindTexture", _c_uint, _c_uint)
    w, h = size
    if samples:
        bind(GL_TEXTURE_2D_MULTISAMPLE, tex.glo)
        proc("glTexImage2DMultisample", _c_uint, ctypes.c_int, _c_uint, ctypes.c_int, ctypes.c_int, ctypes.c_ubyte)(
            GL_TEXTURE_2D_MULTISAMPLE, samples, GL_DEPTH_COMPONENT32F, w, h, GL_TRUE
        )
        bind(GL_TEXTURE_2D_MULTISAMPLE, 0)
    else:
        bind(GL_TEXTURE_2D, tex.glo)
        proc(
            "glTexImage2D",
            _c_uint,
            _c_int,
            _c_int,
            ctypes.c_int,
            ctypes.c_int,
            _c_int,
            _c_uint,
            _c_uint,
            ctypes.c_void_p,
        )(GL_TEXTURE_2D, 0, GL_DEPTH_COMPONENT32F, w, h, 0, GL_DEPTH_COMPONENT, GL_FLOAT, None)
        bind(GL_TEXTURE_2D, 0)
    return tex


def internal_format(tex: moderngl.Texture) -> int:
    bind = proc("glBindTexture", _c_uint, _c_uint)
    v = _c_int()
    bind(GL_TEXTURE_2D, tex.glo)
    proc("glGetTexLevelParameteriv", _c_uint, _c_int, _c_uint, ctypes.POINTER(_c_int))(
        GL_TEXTURE_2D, 0, GL_TEXTURE_INTERNAL_FORMAT, ctypes.byref(v)
    )
    bind(GL_TEXTURE_2D, 0)
    return v.value


def require(ctx: moderngl.Context) -> None:
    """Fail with one sentence when the context lacks what the point pass is written against."""
    if ctx.version_code < 450:
        raise GLUnavailable(f"the point pipeline needs OpenGL 4.5, this context is {ctx.version_code}.")


def copy_image(src: moderngl.Texture, src_xy: tuple[int, int], dst: moderngl.Texture, size: tuple[int, int]) -> None:
    """glCopyImageSubData of a region (same format): a plain copy, no draw (memcpy on llvmpipe)."""
    f = proc(
        "glCopyImageSubData",
        _c_uint,
        _c_uint,
        _c_int,
        _c_int,
        _c_int,
        _c_int,
        _c_uint,
        _c_uint,
        _c_int,
        _c_int,
        _c_int,
        _c_int,
        ctypes.c_int,
        ctypes.c_int,
        ctypes.c_int,
    )
    f(src.glo, GL_TEXTURE_2D, 0, src_xy[0], src_xy[1], 0, dst.glo, GL_TEXTURE_2D, 0, 0, 0, 0, size[0], size[1], 1)


def attrib_divisor(vao: moderngl.VertexArray, location: int, divisor: int) -> None:
    """Instance divisor of one attribute (moderngl only offers 0 and 1; single-pass stereo needs 2)."""
    proc("glVertexArrayBindingDivisor", _c_uint, _c_uint, _c_uint)(vao.glo, location, divisor)


GL_R32UI, GL_RED_INTEGER, GL_UNSIGNED_INT = 0x8236, 0x8D94, 0x1405


def zero_buffer(buf: moderngl.Buffer) -> None:
    """glClearNamedBufferData to zeros: queued like a draw (no map, no wait), a memset on llvmpipe."""
    f = proc("glClearNamedBufferData", _c_uint, _c_uint, _c_uint, _c_uint, ctypes.c_void_p)
    f(buf.glo, GL_R32UI, GL_RED_INTEGER, GL_UNSIGNED_INT, None)


GL_RGBA, GL_UNSIGNED_BYTE = 0x1908, 0x1401


def clear_texture(tex: moderngl.Texture, value: tuple[int, int, int, int] | float) -> None:
    """glClearTexImage of level 0: an RGBA8 texture to ``value`` (bytes), a float depth texture to
    ``value``. On llvmpipe a fill of the memory (0.6 ms at 1280x720), where a framebuffer clear
    not followed by draws costs a flush of the tiles (4 ms)."""
    f = proc("glClearTexImage", _c_uint, _c_int, _c_uint, _c_uint, ctypes.c_void_p)
    if isinstance(value, tuple):
        f(tex.glo, 0, GL_RGBA, GL_UNSIGNED_BYTE, (ctypes.c_ubyte * 4)(*value))
    else:
        f(tex.glo, 0, GL_DEPTH_COMPONENT, GL_FLOAT, (ctypes.c_float * 1)(value))


GL_TEXTURE_BUFFER, GL_RGB32F, GL_MAX_TEXTURE_BUFFER_SIZE = 0x8C2A, 0x8815, 0x8C2B


def max_texture_buffer_size() -> int:
    """GL_MAX_TEXTURE_BUFFER_SIZE: texels a buffer texture may address (GL 4.5 promises 65536)."""
    v = _c_int()
    proc("glGetIntegerv", _c_uint, ctypes.POINTER(_c_int))(GL_MAX_TEXTURE_BUFFER_SIZE, ctypes.byref(v))
    return v.value


def buffer_texture(buf: moderngl.Buffer, internal_format: int) -> int:
    """A buffer texture over ``buf`` (moderngl has none), its GL name. Shaders read it by texelFetch
    through the texture path, which llvmpipe runs vectorised where an SSBO read is a per-lane
    loop; the sampler is bound by ``layout(binding = unit)``: moderngl's uniform setter does not
    know buffer samplers (it leaves them unset, and every fetch reads 0)."""
    name = _c_uint()
    proc("glCreateTextures", _c_uint, _c_int, ctypes.POINTER(_c_uint))(GL_TEXTURE_BUFFER, 1, ctypes.byref(name))
    proc("glTextureBuffer", _c_uint, _c_uint, _c_uint)(name.value, internal_format, buf.glo)
    return name.value


def bind_texture_unit(unit: int, texture: int) -> None:
    proc("glBindTextureUnit", _c_uint, _c_uint)(unit, texture)


def delete_texture(texture: int) -> None:
    proc("glDeleteTextures", _c_int, ctypes.POINTER(_c_uint))(1, ctypes.byref(_c_uint(texture)))
