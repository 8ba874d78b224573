"""bench/gpu/run.sh, the one-command GPU run, at a tiny size on this machine's GL (llvmpipe): every
step runs (GL tests, `pcvr bench render` with both point paths), and what it writes to $OUT is
what the GPU run reports from (JSON with the renderer, the eye size and the headlines, the plots)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_the_gpu_kit_runs_here_at_a_reduced_size(tmp_path):
    out = tmp_path / "out"
    env = dict(os.environ, OUT=str(out), PYTHON=sys.executable, PYTHONPATH=str(ROOT))
    proc = subprocess.run(
        ["bash", str(ROOT / "bench" / "gpu" / "run.sh"), "--smoke"],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]
    log = (out / "run.log").read_text()
    assert "GL tests: exit 0" in log and "bench render: exit 0" in log
    report = json.loads((out / "render.json").read_text())
    assert report["eye_size"] == [64, 72] and report["gl_renderer"]
    assert any("compute" in line for line in report["headlines"])  # both point paths measured
    assert {s["name"] for s in report["scenes"]} and (out / "render.png").stat().st_size > 0
