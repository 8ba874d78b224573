"""One start-up at a time: a dead service is not restarted while another is still starting (lod
loading its kernels), so two start-ups never share the cores render draws with; render's own
restart never waits, and a start-up holds others for ``startup_hold`` seconds at most."""

from __future__ import annotations

import logging
import subprocess
import sys
import time

from services.launcher.supervisor import Supervisor

SLEEPER = [sys.executable, "-c", "import time; time.sleep(60)"]


def _supervisor(tmp_path, names=("lod", "loader"), **kw) -> Supervisor:
    return Supervisor(list(names), str(tmp_path), str(tmp_path / "log"), **kw)


def _starting_lod(sup: Supervisor) -> None:
    """lod's process runs and beats, its kernels still loading (a real process, idle)."""
    lod = sup.children["lod"]
    lod.proc = subprocess.Popen(SLEEPER)
    lod.started = lod.last_beat = time.monotonic()
    sup.heartbeat("lod", "compiling: the selection kernels", {}, lod.pid, starting=True)


def _dead(sup: Supervisor, name: str) -> None:
    """``name`` died and its restart is due now (what check() leaves after a death)."""
    c = sup.children[name]
    c.proc, c.next_start, c.state = None, 0.0, "restarting"


def _stop(sup: Supervisor) -> None:
    for c in sup.children.values():
        if c.proc is not None and c.proc.poll() is None:
            c.proc.kill()
            c.proc.wait()
    sup._logf.close()


def test_a_restart_waits_for_another_service_to_finish_starting(tmp_path, caplog):
    sup = _supervisor(tmp_path)
    try:
        _starting_lod(sup)
        _dead(sup, "loader")
        with caplog.at_level(logging.INFO, logger="launcher"):
            for _ in range(3):
                sup.check()
        loader = sup.children["loader"]
        assert loader.proc is None and loader.held_by == "lod"
        assert sup.status()["loader"]["state"] == "waiting for lod to finish starting"
        held = [r.getMessage() for r in caplog.records if "restarts once" in r.getMessage()]
        assert held == ["loader restarts once lod has started (one start-up at a time)"]  # said once
        # lod's kernels are loaded: its next heartbeat says so, and the loader starts at once
        sup.heartbeat("lod", "waiting for poses", {}, sup.children["lod"].pid, starting=False)
        assert sup.children["lod"].settled
        sup.check()
        assert loader.proc is not None and loader.held_by is None and loader.state == "starting"
    finally:
        _stop(sup)


def test_render_restarts_at_once_while_another_service_starts(tmp_path):
    sup = _supervisor(tmp_path, ("render", "lod"))
    try:
        _starting_lod(sup)
        _dead(sup, "render")
        sup.check()
        assert sup.children["render"].proc is not None
    finally:
        _stop(sup)


def test_a_start_up_holds_others_only_for_startup_hold_seconds(tmp_path):
    sup = _supervisor(tmp_path, startup_hold=0.3)
    try:
        _starting_lod(sup)
        _dead(sup, "loader")
        sup.check()
        assert sup.children["loader"].proc is None
        time.sleep(0.4)  # lod is still compiling (a first run after an install takes ~20 s)
        sup.check()
        assert sup.children["loader"].proc is not None
    finally:
        _stop(sup)


def test_a_process_that_has_not_beaten_yet_is_still_starting(tmp_path):
    sup = _supervisor(tmp_path)
    try:
        lod = sup.children["lod"]
        lod.proc = subprocess.Popen(SLEEPER)
        lod.started = lod.last_beat = time.monotonic()
        assert not lod.settled
        _dead(sup, "loader")
        sup.check()
        assert sup.children["loader"].proc is None
    finally:
        _stop(sup)
