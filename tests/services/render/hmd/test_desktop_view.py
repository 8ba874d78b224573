"""The desktop view (``--hmd desktop``) on a real X display: a mono camera filling a resizable
window, driven by input the X server delivers, read back from the server.

Xvfb and XTEST stand in for a screen, a mouse and a keyboard (:mod:`bench.xdisplay`): the pixels
checked are the window's as the server holds them after the swap, not the renderer's offscreen
target; the drags, wheel steps, double clicks and keys go through the server to glfw, the
backend, render's events, interaction's navigation and back to render's rig. No test is skipped:
without Xvfb or glfw these fail with one sentence saying what to install.
"""

from __future__ import annotations

import io
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from bench.xdisplay import XDisplay
from protocol import shm

ROOT = Path(__file__).resolve().parents[4]
SCENE = {"bbox_min": [-10.0, -5.0, 0.0], "bbox_max": [10.0, 5.0, 4.0]}


@pytest.fixture()
def x(on_display):
    xd = XDisplay(on_display)
    yield xd
    xd.close()


def settle(hmd, seconds: float = 0.15) -> list:
    """The backend's events after the server had time to deliver what was injected."""
    time.sleep(seconds)
    return hmd.poll_input()


def test_the_mono_view_fills_its_window_and_follows_a_resize(x):
    from protocol import config as cfg
    from services.render.hmd import open_hmd
    from services.render.pipeline import PointPipeline
    from services.render.point_renderer import EyeView, NodeDraws

    hmd = open_hmd("desktop", scale=0.15, scene=SCENE)
    try:
        assert hmd.size == (1280, 800) and hmd.eye_count == 1 and hmd.hidden_mesh(0) is None
        l, r, b, t = hmd.tangents(0)
        assert math.isclose(r / t, 1280 / 800) and math.isclose(-l, r) and math.isclose(-b, t)
        ctx = hmd.make_context()
        pipe = PointPipeline(ctx, hmd.size, cfg.defaults(), 10000, eyes=1)
        assert pipe.gbuf.size == (1280, 800)  # one eye wide: no second half to clear or post-process
        pipe.set_hud(["12 fps  1280x800", "unit: ft"])
        win = x.window("pcvr")
        for size in ((1280, 800), (700, 420)):
            if size != hmd.size:
                x.resize(win["id"], *size)
                deadline = time.monotonic() + 10
                while hmd.size != size and time.monotonic() < deadline:
                    settle(hmd, 0.05)
                assert hmd.size == size, hmd.size
                pipe.resize(hmd.size)
            fp = hmd.wait_poses()
            eye = EyeView(np.linalg.inv(fp.head), pipe.eye_projection(hmd.tangents(0)), hmd.hidden_mesh(0))
            pipe.render([eye], NodeDraws(np.zeros(0, np.int64), np.zeros(0, np.float32)))
            hmd.submit(pipe, ctx)
            shown = x.grab(win["id"], *size)
            view = pipe.read_eye(0)[:, :, :3]
            assert shown.shape == (size[1], size[0], 3) and view.shape == shown.shape
            assert np.array_equal(shown, view), "the window does not show the view"
            text = (shown[:60, :200].astype(int).sum(axis=2) > 600).sum()
            assert text > 50, "no heads-up display text in the top left corner"
            assert (shown[60:].astype(int).sum(axis=2) > 600).sum() == 0  # and nothing else there
    finally:
        hmd.close()


def test_mouse_and_keys_through_the_x_server_become_navigation_events(x):
    from services.render.hmd import open_hmd

    hmd = open_hmd("desktop", scale=0.15, scene=SCENE, window=(400, 300))
    try:
        hmd.make_context()
        win = x.window("pcvr")
        x.move(win["x"] + 100, win["y"] + 100)
        settle(hmd)
        x.button(1, True)
        assert settle(hmd) == [("mouse", "button", "orbit", [1.0, 100.0, 100.0])]
        x.move(win["x"] + 130, win["y"] + 90)
        assert settle(hmd) == [("mouse", "drag", "orbit", [30.0, -10.0, 130.0, 90.0])]
        x.button(1, False)
        x.button(3, True)
        x.move(win["x"] + 120, win["y"] + 110)
        x.button(3, False)
        assert settle(hmd) == [
            ("mouse", "button", "orbit", [0.0, 130.0, 90.0]),
            ("mouse", "button", "pan", [1.0, 130.0, 90.0]),
            ("mouse", "drag", "pan", [-10.0, 20.0, 120.0, 110.0]),
            ("mouse", "button", "pan", [0.0, 120.0, 110.0]),
        ]
        x.click(4)
        x.click(4)
        assert settle(hmd) == [("mouse", "scroll", "zoom", [2.0, 120.0, 110.0])]  # one event a frame
        x.click(1)
        x.click(1)
        events = settle(hmd)
        assert ("mouse", "click", "pick", [120.0, 110.0]) in events
        x.key("w", True)
        x.key("d", True)
        fly = settle(hmd)
        assert len(fly) == 1 and fly[0][:3] == ("keyboard", "fly", "move") and fly[0][3][:3] == [1.0, 1.0, 0.0]
        assert 0.1 < fly[0][3][3] <= 0.25  # seconds since the last frame
        x.key("w", False)
        x.key("d", False)
        for keysym in ("z", "u", "F1", "Home", "Escape"):
            x.key(keysym, True)
            x.key(keysym, False)
        keys = [e for e in settle(hmd) if e[1] == "key"]
        assert [e[2] for e in keys if e[3] == [1.0]] == ["z", "u", "f1", "home", "escape"]
    finally:
        hmd.close()


def forward_of(head) -> np.ndarray:
    return -np.asarray(head, np.float64).reshape(4, 4)[:3, 2]


def yaw_of(head) -> float:
    f = forward_of(head)
    return math.degrees(math.atan2(-f[0], f[1]))


def test_whole_run_navigate_resize_and_measure_in_the_window(display, tmp_path):
    """``pcvr run --hmd desktop``: the window shows the data at the window's size, a drag orbits,
    a right drag pans, the wheel zooms towards the cursor, U looks straight down, two double
    clicks measure (the markers show in the window), a resize changes what is drawn, Esc stops."""
    from protocol.addresses import find_runs
    from services.launcher.client import Client
    from services.loader.build import build_dataset

    ds = tmp_path / "autzen.pcvr"
    build_dataset([str(ROOT / "data" / "autzen_trim.laz")], str(ds), quiet=True)
    env = dict(os.environ, DISPLAY=display, PCVR_RUN_BASE=str(tmp_path / "runs"), PYTHONPATH=str(ROOT))
    env.pop("WAYLAND_DISPLAY", None)
    cmd = [sys.executable, "-m", "services.launcher.cli", "run", str(ds), "--hmd", "desktop", "--window", "480x300"]
    proc = subprocess.Popen(
        [*cmd, "--quiet", "--memory", "32M", "--set", "hud=off", "--set", "dynamic_budget=off"],
        cwd=ROOT,
        env=env,
        start_new_session=True,
    )
    xd = XDisplay(display)
    try:
        deadline = time.monotonic() + 120
        info = None
        while time.monotonic() < deadline and info is None:
            info = next((r for r in find_runs(tmp_path / "runs") if r.launcher_pid == proc.pid), None)
            time.sleep(0.2)
        assert info is not None, "no run file"
        c = Client(info, timeout=30)
        while time.monotonic() < deadline and (c.stats(frames=2).points.get("max") or 0) < 1000:
            assert proc.poll() is None, "the launcher exited"
        st = c.status()
        assert st.hmd == "desktop" and st.services["render"]["ready"]
        win = xd.window("pcvr")
        assert (win["width"], win["height"]) == (480, 300)

        def shown() -> np.ndarray:
            return xd.grab(win["id"], win["width"], win["height"])

        def head() -> np.ndarray:
            frame = c.status().frames
            while c.status().frames < frame + 3:  # a move published now is drawn by then
                time.sleep(0.05)
            return np.asarray(c.status().head, np.float64).reshape(4, 4)

        def drag(button: int, dx: int, dy: int, at=(240, 150)) -> None:
            xd.move(win["x"] + at[0], win["y"] + at[1])
            time.sleep(0.1)
            xd.button(button, True)
            for k in range(1, 6):  # over several frames, as a hand moves
                xd.move(win["x"] + at[0] + dx * k // 5, win["y"] + at[1] + dy * k // 5)
                time.sleep(0.05)
            time.sleep(0.1)
            xd.button(button, False)
            time.sleep(0.3)

        def path_chosen() -> bool:
            """Whether render has settled on a point path (while ``point_path auto`` times the two,
            consecutive frames alternate between them and differ by a few pixels)."""
            return c.status().services["render"]["counters"].get("point_path", "measuring") != "measuring"

        def still(width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
            """The window's pixels and render's image, once the view holds still."""
            for _ in range(40):
                a = np.asarray(Image.open(io.BytesIO(c.screenshot("left"))))[:, :, :3]
                img = xd.grab(win["id"], width, height)
                b = np.asarray(Image.open(io.BytesIO(c.screenshot("left"))))[:, :, :3]
                if np.array_equal(a, b) and path_chosen():
                    break
            return img, a

        # the window's own pixels: the data, as the screenshot has it (the view held still)
        img, a = still(480, 300)
        assert img.shape == (300, 480, 3) and a.shape == img.shape
        assert np.array_equal(img, a), "the window does not show what render drew"
        assert len(np.unique(img.reshape(-1, 3), axis=0)) > 100, "no data in the window"

        h0 = head()
        drag(1, 100, 0)  # orbit: the view turns 0.3 degrees per pixel about the pivot, level
        h1 = head()
        assert abs((yaw_of(h1) - yaw_of(h0) + 30.0 + 180) % 360 - 180) < 1.0, (yaw_of(h0), yaw_of(h1))
        assert abs(forward_of(h1)[2] - forward_of(h0)[2]) < 1e-6
        assert np.linalg.norm(h1[:3, 3] - h0[:3, 3]) > 1.0  # about a point ahead, not in place
        drag(3, 60, 0)  # pan: the view slides left (the scene follows the cursor right), turns not
        h2 = head()
        d = h2[:3, 3] - h1[:3, 3]
        assert np.allclose(h2[:3, :3], h1[:3, :3], atol=1e-9)
        assert np.dot(d, h1[:3, 0]) < -1.0 and abs(np.dot(d, forward_of(h1))) < 1e-6 * np.linalg.norm(d) + 1e-9
        xd.move(win["x"] + 240, win["y"] + 150)
        xd.click(4)  # the wheel, up: towards what is under the cursor (the centre of the view)
        time.sleep(0.2)
        h3 = head()
        d = h3[:3, 3] - h2[:3, 3]
        assert np.linalg.norm(d) > 1.0 and np.dot(d / np.linalg.norm(d), forward_of(h2)) > 0.999
        xd.key("u", True)
        xd.key("u", False)
        time.sleep(0.3)
        h4 = head()
        assert np.allclose(forward_of(h4), [0, 0, -1], atol=1e-9) and np.allclose(h4[:3, 1], [0, 1, 0], atol=1e-9)

        # two double clicks on data: a measurement, its markers in the window
        time.sleep(0.5)
        img = shown()
        background = img[0, 0]
        spots = [(200, 150), (280, 160)]
        for px, py in spots:
            assert not np.array_equal(img[py, px], background), "no data under the cursor to pick"
        c.measure_clear()
        for px, py in spots:
            xd.move(win["x"] + px, win["y"] + py)
            time.sleep(0.1)
            xd.click(1)
            xd.click(1)
            time.sleep(0.5)
        ml = c.measurements()
        deadline2 = time.monotonic() + 10
        while not ml.measurements and time.monotonic() < deadline2:
            time.sleep(0.2)
            ml = c.measurements()
        assert len(ml.points) == 2 and len(ml.measurements) == 1, ml
        m = ml.measurements[0]
        assert m["slope"] > 0 and m["unit"] == "foot"
        time.sleep(1.5)  # interaction publishes the overlay; render draws it
        img = shown()
        magenta = (img[:, :, 0] > 200) & (img[:, :, 1] < 60) & (img[:, :, 2] > 200)
        for px, py in spots:
            assert magenta[py - 6 : py + 7, px - 6 : px + 7].any(), f"no marker at {px, py} in the window"

        # a resize: render draws at the window's new size from the next frame on
        xd.resize(win["id"], 600, 360)
        deadline2 = time.monotonic() + 20
        while time.monotonic() < deadline2:
            png = Image.open(io.BytesIO(c.screenshot("left")))
            if png.size == (600, 360):
                break
            time.sleep(0.2)
        assert png.size == (600, 360)
        time.sleep(0.3)
        img = xd.grab(win["id"], 600, 360)
        assert img.shape == (360, 600, 3) and len(np.unique(img.reshape(-1, 3), axis=0)) > 100
        assert np.array_equal(*still(600, 360)), "the resized window does not show what render drew"
        xd.key("Escape", True)
        xd.key("Escape", False)
        assert proc.wait(timeout=30) == 0
    finally:
        xd.close()
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert shm.segments(f"pcvr_{proc.pid}_") == []
