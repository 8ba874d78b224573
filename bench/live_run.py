"""A whole `pcvr run` started for a benchmark: a launcher process of its own, found through its
run file. The runtime, hold and soak benchmarks measure a real run the way a user starts one."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def add_render_niceness(p: argparse.ArgumentParser, why: str) -> None:
    """``--render-niceness N``, passed on to the run (unset: the run's default)."""
    p.add_argument(
        "--render-niceness",
        type=int,
        default=None,
        metavar="N",
        help=f"pcvr run --render-niceness (unset: its default): {why}",
    )


def render_niceness_options(n: int | None) -> list[str]:
    """The ``pcvr run`` options of :func:`add_render_niceness`'s value."""
    return [] if n is None else ["--render-niceness", str(n)]


def run_base() -> Path:
    return Path(os.environ.get("PCVR_RUN_BASE") or f"/tmp/pcvr-bench-{os.getuid()}")


def start_run(datasets: list[str], options: list[str], base: Path) -> subprocess.Popen:
    """``pcvr run DATASETS... --quiet --run-base BASE OPTIONS...`` in a session of its own."""
    cmd = [
        sys.executable,
        "-m",
        "services.launcher.cli",
        "run",
        *datasets,
        "--quiet",
        "--run-base",
        str(base),
        *options,
    ]
    return subprocess.Popen(cmd, cwd=ROOT, start_new_session=True)


def wait_for_run(launcher: subprocess.Popen, base: Path, timeout: float = 90.0):
    """The run file of ``launcher`` once render is listed in it, or None after ``timeout`` seconds."""
    from protocol.addresses import find_runs

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        info = next((r for r in find_runs(base) if r.launcher_pid == launcher.pid and "render" in r.pids), None)
        if info is not None:
            return info
        time.sleep(0.1)
    return None
