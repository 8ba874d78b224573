"""A launcher killed with -9 leaves its pool behind; the next launcher removes it (pid in the name)."""

import os
import subprocess

from protocol import shm
from services.launcher.run_dir import clean_stale_segments


def test_segments_of_dead_launchers_are_removed_live_ones_kept():
    dead = subprocess.Popen(["true"])
    dead.wait()
    stale = shm.PoolSpec(f"pcvr_{dead.pid}_test_pool", 1, 4096)
    live = shm.PoolSpec(f"pcvr_{os.getpid()}_test_pool", 1, 4096)
    old_style = shm.PoolSpec(f"pcvr_20261213185958{os.getpid()}_pool", 1, 4096)  # no pid: never touched
    pools = [shm.Pool.create(s) for s in (stale, live, old_style)]
    try:
        clean_stale_segments()
        left = shm.segments("pcvr_")
        assert stale.name not in left and live.name in left and old_style.name in left
    finally:
        for p, s in zip(pools, (stale, live, old_style)):
            p.close()
            shm.unlink(s.name)


def _start(tmp_path, dataset):
    import sys
    from pathlib import Path

    env = dict(os.environ, PCVR_RUN_BASE=str(tmp_path / "runs"))
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "services.launcher.cli",
            "run",
            dataset,
            "--quiet",
            "--scale",
            "0.1",
            "--pipeline",
            "simple",
            "--memory",
            "16M",
        ],
        env=env,
        start_new_session=True,
        cwd=Path(__file__).resolve().parents[3],
    )


def _wait_run(tmp_path, proc, timeout=60):
    import time

    from protocol.addresses import find_runs
    from services.launcher.client import Client

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        runs = [r for r in find_runs(tmp_path / "runs") if r.launcher_pid == proc.pid and "render" in r.pids]
        if runs:
            c = Client(runs[0], timeout=10)
            if c.status().frames > 2:
                return runs[0]
        time.sleep(0.3)
    raise AssertionError("run did not start")


def test_sigterm_and_launcher_kill_9(tmp_path):
    import signal
    import time
    from pathlib import Path

    from services.loader.build import build_dataset

    ds = str(tmp_path / "autzen.pcvr")
    build_dataset([str(Path(__file__).resolve().parents[3] / "data" / "autzen_trim.laz")], ds)
    # SIGTERM: everything stops, exit 0, nothing left in /dev/shm
    proc = _start(tmp_path, ds)
    info = _wait_run(tmp_path, proc)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=30) == 0
    assert shm.segments(info.shm_prefix) == []
    # kill -9 of the launcher itself: the children notice and exit, the next launcher removes the pool
    proc = _start(tmp_path, ds)
    info = _wait_run(tmp_path, proc)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    deadline = time.monotonic() + 20
    children = [pid for name, pid in info.pids.items() if name != "launcher"]
    while time.monotonic() < deadline and any(_alive(p) for p in children):
        time.sleep(0.2)
    left = [open(f"/proc/{p}/cmdline").read() + open(f"/proc/{p}/stat").read() for p in children if _alive(p)]
    assert not left, f"orphaned services kept running: {left}"
    # (another launcher starting meanwhile may already have removed it: the point is that one does)
    clean_stale_segments()
    assert shm.segments(info.shm_prefix) == []


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie (exited, not yet reaped by init) counts as gone
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False
