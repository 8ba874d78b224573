import pytest


@pytest.fixture(scope="session")
def gl_ctx():
    moderngl = pytest.importorskip("moderngl")
    try:
        ctx = moderngl.create_standalone_context(backend="egl", require=450)
    except Exception as exc:  # no EGL / GL 4.5 on this machine
        pytest.skip(f"no headless OpenGL 4.5 context: {exc}")
    yield ctx
    ctx.release()
