"""Render starts, and restarts, at a higher CPU priority than the launcher where the user may set
one (the highest allowed where less, with a warning), and every other service at a lower one."""

from __future__ import annotations

import ctypes
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import pytest

from services.launcher.supervisor import Supervisor, allowed_niceness

ROOT = Path(__file__).resolve().parents[3]
CAP_SYS_NICE = 23
PR_CAPBSET_DROP = 24


def _niceness(pid: int) -> int:
    """The niceness of ``pid`` (its main thread), from /proc (readable until it is waited for)."""
    with open(f"/proc/{pid}/stat") as f:
        return int(f.read().rsplit(")", 1)[1].split()[16])


def _may_raise_priority() -> bool:
    """Whether this process holds CAP_SYS_NICE (root does, unless it was dropped)."""
    with open("/proc/self/status") as f:
        eff = next(int(line.split()[1], 16) for line in f if line.startswith("CapEff:"))
    return bool(eff >> CAP_SYS_NICE & 1)


def _stop(sup: Supervisor) -> None:
    for c in sup.children.values():
        if c.proc is not None:
            c.proc.kill()
            c.proc.wait()
    sup._logf.close()


def test_render_starts_higher_and_the_others_lower_than_the_launcher_and_a_restart_keeps_it(tmp_path):
    sup = Supervisor(
        ["render", "lod"], str(tmp_path), str(tmp_path / "log"), niceness={"lod": 5, "render": -10}, max_restarts=5
    )
    own = os.getpriority(os.PRIO_PROCESS, 0)
    render_expected = max(own - 10, -20) if _may_raise_priority() else own
    try:
        sup.start_all()
        render, lod = sup.children["render"], sup.children["lod"]
        assert _niceness(lod.pid) == min(own + 5, 19) and _niceness(render.pid) == render_expected
        status = sup.status()
        assert (status["lod"]["niceness"], status["render"]["niceness"]) == (min(own + 5, 19), render_expected)
        first = lod.pid
        lod.proc.kill()  # (no run directory: it would exit soon anyway) a restart is niced again
        lod.proc.wait()
        deadline = time.monotonic() + 10
        while lod.pid in (0, first):
            assert time.monotonic() < deadline, "lod was not restarted"
            sup.check()
            time.sleep(0.05)
        assert _niceness(lod.pid) == min(own + 5, 19)
    finally:
        _stop(sup)


_PROBE = """
import logging, sys
sys.path.insert(0, sys.argv[1])
logging.basicConfig(level=logging.INFO, stream=sys.stdout, format="%(levelname)s %(message)s")
import pytest

from services.launcher.supervisor import Supervisor, allowed_niceness
sup = Supervisor(["render"], sys.argv[2], sys.argv[2] + "/log", niceness={"render": -10})
sup.start_all()
sup.start("render")  # a second start: warned about once
print("NICENESS", sup.status()["render"]["niceness"])
for c in sup.children.values():
    c.proc.kill()
    c.proc.wait()
"""


def _unprivileged():
    """A child's pre-exec: RLIMIT_NICE at 0 (no lower niceness) and, where held, CAP_SYS_NICE dropped."""

    def preexec():
        resource.setrlimit(resource.RLIMIT_NICE, (0, resource.getrlimit(resource.RLIMIT_NICE)[1]))
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(PR_CAPBSET_DROP, CAP_SYS_NICE, 0, 0, 0) != 0 and _may_raise_priority():
            raise OSError(ctypes.get_errno(), "cannot drop CAP_SYS_NICE")

    return preexec


def test_without_the_privilege_render_runs_at_the_launchers_priority_and_says_so_once(tmp_path):
    own = os.getpriority(os.PRIO_PROCESS, 0)
    out = subprocess.run(
        [sys.executable, "-c", _PROBE, str(ROOT), str(tmp_path)],
        preexec_fn=_unprivileged(),
        capture_output=True,
        text=True,
        timeout=60,
    ).stdout
    assert f"NICENESS {own}" in out, out
    warnings = [line for line in out.splitlines() if "a higher CPU priority needs CAP_SYS_NICE" in line]
    assert len(warnings) == 1, out
    assert f"render runs at niceness {own}, not the {own - 10} asked for" in warnings[0]
    assert f"RLIMIT_NICE of {30 - own}" in warnings[0]


@pytest.mark.parametrize(
    ("want", "own", "rlimit", "expected"),
    [
        (-10, 0, 0, 0),  # the default limit: no lower niceness
        (-10, 0, 25, -5),  # RLIMIT_NICE 25: down to -5
        (-10, 0, 30, -10),
        (-10, 0, 40, -10),  # never lower than asked
        (5, 0, 0, 5),  # a higher niceness needs nothing
        (-3, 5, 10, 5),  # allowed down to 10 only: stays at the launcher's
        (-3, 5, 18, 2),
    ],
)
def test_the_niceness_allowed_without_the_privilege_follows_rlimit_nice(want, own, rlimit, expected):
    assert allowed_niceness(want, own, rlimit) == expected
