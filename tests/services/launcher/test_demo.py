"""`pcvr demo`, the README's main job, end to end: builds the bundled samples (into a cache of its
own here), flies, measures between the two known autzen points and photographs the measurement,
stops cleanly. The measured distance must be the one laspy's own integers give."""

from __future__ import annotations

import json
import os
import re
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from protocol import shm
from tests.live_run import png_rgb

ROOT = Path(__file__).resolve().parents[3]


def test_the_demo_flies_measures_and_stops_cleanly(tmp_path):
    laspy = pytest.importorskip("laspy")
    from services.launcher.demo_cli import AUTZEN_PICKS
    from services.render.pipeline.overlay import MARKER_COLOR

    out = tmp_path / "demo"
    env = dict(os.environ, PCVR_CACHE=str(tmp_path / "cache"), PCVR_RUN_BASE=str(tmp_path / "runs"))
    proc = subprocess.run(
        [str(Path(sys.executable).with_name("pcvr")), "demo", "--seconds", "3", "-o", str(out), "--hmd", "simulated"],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr and "stopped cleanly (exit 0)" in proc.stdout
    for name in ("left", "right", "flight_left", "flight_right", "measure_left", "measure_right"):
        assert (out / f"{name}.png").stat().st_size > 0, name
    summary = json.loads((out / "summary.json").read_text())
    assert all(s["restarts"] == 0 for s in summary["services"].values()), summary["services"]
    # the target it holds: one this machine reaches (llvmpipe here), the fraction on time, the plot
    target = summary["target"]
    assert target["software"] == ("llvmpipe" in target["gl_renderer"] or "softpipe" in target["gl_renderer"])
    assert target["target_fps"] < 90 if target["software"] else target["target_fps"] == 90
    assert target["frames"] > 0 and 0.0 <= target["on_time"] <= 1.0
    assert f"{target['on_time'] * 100:.0f} % of {target['frames']} frames on time" in proc.stdout
    assert (out / "frame_times.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the stills at the headset's full per-eye resolution (the simulated Vive: 1080x1200)
    for name in ("left", "right", "measure_left"):
        assert struct.unpack(">II", (out / f"{name}.png").read_bytes()[16:24]) == (1080, 1200), name
    # the truth: the stored points nearest the two picks, differenced in their integers
    las = laspy.read(str(ROOT / "data" / "autzen_trim.laz"))
    ints = np.c_[np.asarray(las.X), np.asarray(las.Y), np.asarray(las.Z)].astype(np.int64)
    world = ints * np.asarray(las.header.scales) + np.asarray(las.header.offsets)
    a, b = (int(np.argmin(np.linalg.norm(world - np.asarray(p), axis=1))) for p in AUTZEN_PICKS)
    want = float(np.linalg.norm((ints[b] - ints[a]) * np.asarray(las.header.scales)))
    m = summary["measurement"]
    assert m["unit"] == "foot" and m["how"] == "quantized" and abs(m["slope"] - want) < 1e-6
    assert f"measured {want:.3f} ft" in proc.stdout
    img = png_rgb((out / "measure_left.png").read_bytes())
    assert (np.abs(img - np.asarray(MARKER_COLOR)).max(axis=2) <= 2).sum() > 20  # the two markers
    run_id = re.search(r"demo: run (\S+) started", proc.stdout).group(1).replace("-", "")
    assert [s for s in shm.segments("pcvr_") if run_id in s] == []  # the launcher cleaned up
    assert not list((tmp_path / "runs").glob("*/run.json"))
