"""`pcvr ui`: --screenshot writes a PNG of the filled panel; no run, no reply or no display is one
sentence and exit status 2; the launcher module imports no Qt."""

from __future__ import annotations

import os
import socket
import subprocess
import sys

import numpy as np

from .conftest import ROOT


def pcvr_ui(*args, env=None, timeout=120):
    base = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "QT_QPA_PLATFORM")}
    return subprocess.run(
        [sys.executable, "-m", "services.launcher.cli", "ui", *args],
        cwd=ROOT,
        env={**base, **(env or {})},
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def test_screenshot_writes_a_png_of_the_panel(run, tmp_path):
    from PIL import Image

    out = tmp_path / "docs" / "panel.png"
    proc = pcvr_ui("--screenshot", str(out), env={"PCVR_RUN_BASE": str(run["base"])})  # newest run, no display
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.strip() == f"wrote {out}"
    assert out.stat().st_size > 20_000
    img = np.asarray(Image.open(out).convert("RGB")).astype(np.int32)
    assert img.shape[:2] == (920, 1340)  # the whole window, at its default size
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 200  # text, widgets, plot, thumbnails: not blank


def test_screenshot_with_an_explicit_run_file(run, tmp_path):
    out = tmp_path / "p.png"
    proc = pcvr_ui("--run", os.path.join(run["info"].run_dir, "run.json"), "--screenshot", str(out))
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_no_run_is_one_sentence_and_status_2(tmp_path):
    proc = pcvr_ui(env={"PCVR_RUN_BASE": str(tmp_path), "QT_QPA_PLATFORM": "offscreen"})
    assert proc.returncode == 2
    assert proc.stderr == "pcvr ui: no running pcvr found (start one with `pcvr run` or `pcvr demo`).\n"
    proc = pcvr_ui("--run", str(tmp_path / "nope"), "--screenshot", str(tmp_path / "x.png"))
    assert proc.returncode == 2 and proc.stderr.startswith(f"pcvr ui: no pcvr run at {tmp_path / 'nope'}")
    assert "Traceback" not in proc.stderr and proc.stderr.count("\n") == 1
    assert not (tmp_path / "x.png").exists()


def test_an_endpoint_that_does_not_answer(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = pcvr_ui("--endpoint", f"tcp://127.0.0.1:{port}", "--timeout", "1", "--screenshot", str(tmp_path / "x.png"))
    assert proc.returncode == 2
    assert proc.stderr == f"pcvr ui: no reply to 'status' from tcp://127.0.0.1:{port} within 1 s.\n"


def test_no_display_is_one_sentence_and_status_2(run):
    proc = pcvr_ui(env={"PCVR_RUN_BASE": str(run["base"])})
    assert proc.returncode == 2
    assert proc.stderr.startswith("pcvr ui: no display is available") and proc.stderr.count("\n") == 1
    assert "QT_QPA_PLATFORM=offscreen" in proc.stderr and "--screenshot" in proc.stderr


def test_help_lists_the_options():
    proc = pcvr_ui("--help")
    assert proc.returncode == 0
    for opt in ("--run", "--endpoint", "--screenshot", "--shots", "--timeout"):
        assert opt in proc.stdout


def test_the_cli_module_imports_no_qt():
    code = (
        "import sys, services.ui.cli, services.launcher.cli as c; c.build_parser(); "
        "print(sorted(m for m in sys.modules if m.startswith(('PySide6', 'shiboken6', 'services.ui')) "
        "and m not in ('services.ui', 'services.ui.cli')))"
    )
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


def test_no_display_reason():
    from services.ui.cli import no_display_reason

    assert no_display_reason({}, "linux").startswith("no display is available")
    assert no_display_reason({"DISPLAY": ":0"}, "linux") is None
    assert no_display_reason({"WAYLAND_DISPLAY": "wayland-0"}, "linux") is None
    assert no_display_reason({"QT_QPA_PLATFORM": "offscreen"}, "linux") is None
    assert no_display_reason({}, "darwin") is None


def test_the_window_runs_until_ctrl_c(run):
    import signal
    import time

    base = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    proc = subprocess.Popen(
        [sys.executable, "-m", "services.launcher.cli", "ui"],
        cwd=ROOT,
        env={**base, "QT_QPA_PLATFORM": "offscreen", "PCVR_RUN_BASE": str(run["base"])},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        time.sleep(4)
        assert proc.poll() is None, proc.communicate()[1][-2000:]
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0 and "Traceback" not in err, err[-2000:]
