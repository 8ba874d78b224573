"""An Xvfb display for the desktop backends' tests: the real X server and glfw, no screen needed."""

from __future__ import annotations

import pytest

from bench.xdisplay import XError, start_xvfb, stop_xvfb


@pytest.fixture(scope="module")
def display():
    """The name (``:N``) of an Xvfb server for the module's tests; 1600x1000 leaves room for the
    windows they open and resize. Without Xvfb or glfw the test fails with the sentence saying
    what to install (never skipped)."""
    try:
        proc, name = start_xvfb("1600x1000x24")
    except XError as exc:
        pytest.fail(str(exc))
    yield name
    stop_xvfb(proc)


@pytest.fixture()
def on_display(display, monkeypatch):
    """``DISPLAY`` set to that server for one test, and no Wayland display that glfw would prefer."""
    monkeypatch.setenv("DISPLAY", display)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    return display
