"""The side-by-side stereo desktop backend (``--hmd desktop-stereo``) on a real X display: Xvfb, started here, and glfw's own libglfw.

No test is skipped: without ``Xvfb`` on PATH (Debian: ``apt-get install -y xvfb``) or the ``glfw``
package (``pip install glfw``) these tests fail with one sentence saying what to install. The
window's OpenGL 4.5 context is Mesa's llvmpipe through GLX, as a desktop without a GPU has it.

What is checked: ``probe`` accepts the display; the window shows the left eye's texture in its
left half and the right eye's in its right half (read back at the moment of the swap); keys,
Esc and closing the window become the input events interaction maps to actions; and a whole
``pcvr run --hmd desktop-stereo`` renders in the window's context, answers the API and stops
cleanly. The mono desktop view (``--hmd desktop``) is tested in :mod:`test_desktop_view`.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from protocol import messages as M
from protocol import shm

ROOT = Path(__file__).resolve().parents[4]
SCENE = {"bbox_min": [-10.0, -5.0, 0.0], "bbox_max": [10.0, 5.0, 4.0]}


@pytest.fixture()
def desktop(on_display):
    from services.render.hmd import open_hmd, probe

    assert probe("desktop-stereo") is None
    hmd = open_hmd("desktop-stereo", scale=0.1, scene=SCENE)
    try:
        yield hmd
    finally:
        hmd.close()


class _Eyes:
    """What submit needs of a pipeline: one texture per eye."""

    def __init__(self, ctx, size, colours):
        self.tex = []
        for c in colours:
            t = ctx.texture(size, 4)
            t.write(np.tile(np.array([*c, 255], np.uint8), size[0] * size[1]).tobytes())
            self.tex.append(t)

    def eye_texture(self, eye):
        return self.tex[eye]


def test_window_shows_left_eye_left_and_right_eye_right(desktop, monkeypatch):
    hmd = desktop
    ctx = hmd.make_context()
    assert ctx.version_code >= 450
    w, h = hmd.size
    assert (w, h) == (108, 120)
    assert hmd.glfw.get_framebuffer_size(hmd.window) == (2 * w, h)
    shown = []
    real_swap = hmd.glfw.swap_buffers

    def swap(window):  # the window's back buffer at the moment it is shown
        shown.append(
            np.frombuffer(ctx.screen.read(viewport=(0, 0, 2 * w, h), components=3), np.uint8).reshape(h, 2 * w, 3)
        )
        real_swap(window)

    monkeypatch.setattr(hmd.glfw, "swap_buffers", swap)
    pipe = _Eyes(ctx, (w, h), [(220, 30, 30), (30, 200, 40)])
    fp = hmd.wait_poses()
    assert fp.head.shape == (4, 4) and fp.t_display > time.monotonic()
    hmd.submit(pipe, ctx)
    assert len(shown) == 1
    img = shown[0]
    assert (img[:, :w] == (220, 30, 30)).all(), "left half is not the left eye"
    assert (img[:, w:] == (30, 200, 40)).all(), "right half is not the right eye"
    # again with the eyes swapped: the window follows the textures, frame by frame
    pipe.tex.reverse()
    hmd.submit(pipe, ctx)
    assert (shown[1][:, :w] == (30, 200, 40)).all() and (shown[1][:, w:] == (220, 30, 30)).all()


def test_keys_escape_and_closing_the_window_become_input(desktop):
    from services.interaction.service import map_event

    hmd = desktop
    glfw = hmd.glfw
    hmd.make_context()
    for key in (glfw.KEY_W, glfw.KEY_ESCAPE):
        hmd._on_key(hmd.window, key, glfw.get_key_scancode(key), glfw.PRESS, 0)
        hmd._on_key(hmd.window, key, glfw.get_key_scancode(key), glfw.REPEAT, 0)  # repeats are dropped
        hmd._on_key(hmd.window, key, glfw.get_key_scancode(key), glfw.RELEASE, 0)
    events = hmd.poll_input()
    assert events == [
        ("keyboard", "key", "w", [1.0]),
        ("keyboard", "key", "w", [0.0]),
        ("keyboard", "key", "escape", [1.0]),
        ("keyboard", "key", "escape", [0.0]),
    ]
    assert hmd.poll_input() == []
    glfw.set_window_should_close(hmd.window, True)  # the window's close button
    events = hmd.poll_input()
    assert events == [("keyboard", "key", "quit", [1.0])]
    assert not glfw.window_should_close(hmd.window)  # the launcher decides; the window stays
    actions = [map_event(M.InputEvent(*e), {}, 1.0) for e in events]
    assert isinstance(actions[0][0], M.ShutdownAsked)
    assert map_event(M.InputEvent("keyboard", "key", "w", [1.0]), {}, 2.0)[0] == M.RigMove(translate=[0, 2.0, 0])
    hmd._on_key(hmd.window, glfw.KEY_LEFT, glfw.get_key_scancode(glfw.KEY_LEFT), glfw.PRESS, 0)  # named
    assert hmd.poll_input() == [("keyboard", "key", "left", [1.0])]


def test_probe_refuses_without_a_display(monkeypatch):
    from services.render.hmd import probe

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert "needs a display" in probe("desktop")


def test_whole_run_on_the_desktop_hmd(display, tmp_path):
    from protocol.addresses import find_runs
    from services.launcher.client import Client
    from services.loader.build import build_dataset

    ds = tmp_path / "autzen.pcvr"
    build_dataset([str(ROOT / "data" / "autzen_trim.laz")], str(ds), quiet=True)
    env = dict(os.environ, DISPLAY=display, PCVR_RUN_BASE=str(tmp_path / "runs"))
    env.pop("WAYLAND_DISPLAY", None)
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "services.launcher.cli",
            "run",
            str(ds),
            "--hmd",
            "desktop-stereo",
            "--scale",
            "0.1",
            "--quiet",
            "--memory",
            "32M",
        ],
        cwd=ROOT,
        env=env,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 90
        info = None
        while time.monotonic() < deadline and info is None:
            info = next((r for r in find_runs(tmp_path / "runs") if r.launcher_pid == proc.pid), None)
            time.sleep(0.2)
        assert info is not None, "no run file"
        c = Client(info, timeout=30)
        while time.monotonic() < deadline and c.status().frames < 10:
            assert proc.poll() is None, "the launcher exited"
            time.sleep(0.3)
        st = c.status()
        assert st.hmd == "desktop-stereo" and st.frames >= 10, st.frames
        assert st.services["render"]["ready"] and st.services["render"]["restarts"] == 0
        png = c.screenshot("left")
        assert png[:8] == b"\x89PNG\r\n\x1a\n"
        c.send_input("key", "escape", [1.0])  # Esc: interaction asks the launcher to stop
        assert proc.wait(timeout=30) == 0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert shm.segments(f"pcvr_{proc.pid}_") == []
    log = (Path(info.run_dir) / "pcvr.log").read_text()
    assert "desktop-stereo HMD, 2 eyes of 108x120" in log and "shutdown asked for" in log


def test_a_display_that_does_not_answer_is_one_sentence_and_no_restarts(tmp_path):
    """DISPLAY names a server that is not there (a stale ssh -X, a closed Xvfb): the probe passes
    (DISPLAY is set, glfw is installed), glfw.init fails in render; render exits with the
    HMD-unavailable code and the launcher stops with exit code 3 and one sentence, no restarts."""
    pytest.importorskip("glfw")
    from services.loader.build import build_dataset

    ds = tmp_path / "vol.pcvr"
    build_dataset([str(ROOT / "data" / "vol_total.laz")], str(ds), quiet=True)
    env = dict(os.environ, DISPLAY=":99999", PCVR_RUN_BASE=str(tmp_path / "runs"))
    env.pop("WAYLAND_DISPLAY", None)
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "services.launcher.cli",
            "run",
            str(ds),
            "--hmd",
            "desktop",
            "--scale",
            "0.1",
            "--memory",
            "32M",
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=90,
    )
    out = proc.stdout + proc.stderr
    assert proc.returncode == 3, out[-3000:]
    assert "Traceback" not in out, out[-3000:]
    assert "render cannot run here (exit 3)" in out and out.count("started render") == 1, out[-3000:]
    text = next((tmp_path / "runs").rglob("pcvr.log")).read_text()  # render's own sentence: in the run's log
    lines = [ln for ln in text.splitlines() if ln.split()[1:2] == ["render"] and "started, pid" not in ln]
    assert len(lines) == 1 and "cannot open display :99999" in lines[0], text[-3000:]
    assert lines[0].endswith("; use --hmd simulated."), lines[0]
    assert "Traceback" not in text and "GLFWError" not in text and "restart" not in text.lower(), text[-3000:]
