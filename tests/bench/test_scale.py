"""`pcvr bench scale` at a tiny size, whole (a streamed build, then a real run flying the path),
so the benchmark cannot rot; its figures are measured, never asserted here."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from bench.scale import headline, plot

ROOT = Path(__file__).parents[2]


def test_tiny_scale_run_builds_views_and_cleans_up(tmp_path):
    out, plot, work = tmp_path / "scale.json", tmp_path / "scale.png", tmp_path / "work"
    r = subprocess.run(
        [sys.executable, "-m", "services.launcher.cli", "bench", "scale", "--sizes", "2e5"]
        + ["--flyover-seconds", "2", "--orbit-seconds", "1", "--budget", "20000"]
        + ["--workdir", str(work), "--out", str(out), "--plot", str(plot)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert "== headline ==" in r.stdout and "2e5: built in" in r.stdout
    row = json.loads(out.read_text())["rows"][0]
    assert row["points"] == 200_000 and row["nodes"] > 1 and row["bytes_per_point"] > 30
    assert row["peak_rss"] > 0 and row["rate"] > 0
    view = row["view"]
    assert view["frames"] > 0 and view["render_cpu_ms"]["n"] == view["frames"]
    assert view["points"] > 0 and view["uploads"] > 0  # the run drew the built dataset
    assert plot.stat().st_size > 1000
    assert not list(work.iterdir())  # datasets are deleted after their size without --keep


def _row(n, wall, peak, select, render, p50, p95):
    view = {
        "select_ms": {"p50": select},
        "render_cpu_ms": {"p50": render},
        "load_ms": {"p50": p50, "p95": p95},
    }
    return {"n": n, "wall": wall, "rate": n / wall, "peak_rss": peak, "bytes_per_point": 40.0, "view": view}


def test_headline_compares_against_the_smallest_size():
    rows = [_row(10**7, 5.0, 500 << 20, 1.0, 10.0, 100, 200), _row(10**9, 700.0, 700 << 20, 1.2, 11.0, 150, 250)]
    lines = headline(rows, "680M")
    assert lines[0] == "build rate against 1e7: 1e7 2.00 M/s (1.00x), 1e9 1.43 M/s (0.71x)"
    assert "1e9: built in 700.0 s (goal: under 10 min: MISSED)" in lines[2] and "OVER" in lines[2]
    assert "within" in lines[1]
    assert "node load p50 1.50x" in lines[3] and "LoD selection p50 1.20x" in lines[3]
    assert lines[4].startswith("worst viewing ratio 1.50x") and "MISSED" in lines[4]


def test_a_build_only_run_is_plotted_without_viewing_figures(tmp_path):
    rows = [_row(10**7, 5.0, 500 << 20, 1.0, 10.0, 100, 200), _row(10**8, 60.0, 560 << 20, 1.0, 10.0, 100, 200)]
    for r in rows:
        del r["view"]  # --no-view
    plot(rows, str(tmp_path / "scale.png"))
    assert (tmp_path / "scale.png").stat().st_size > 1000
