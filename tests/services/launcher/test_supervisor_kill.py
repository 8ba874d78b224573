"""A hung service that does not die at once on SIGKILL (stuck in an uninterruptible call) does not
freeze the launcher: check() waits a second at most, marks it ``killing`` and picks it up later."""

from __future__ import annotations

import subprocess
import sys
import time

from services.launcher.supervisor import Supervisor

STUBBORN = "import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); print('up', flush=True); time.sleep(60)"


def test_a_child_that_outlives_its_sigkill_is_picked_up_at_the_next_check(tmp_path, monkeypatch):
    sup = Supervisor(["render"], str(tmp_path), str(tmp_path / "log"), hang_timeout=0.2)
    c = sup.children["render"]
    c.proc = subprocess.Popen([sys.executable, "-c", STUBBORN], stdout=subprocess.PIPE, text=True)
    try:
        assert c.proc.stdout.readline().strip() == "up"
        c.beats, c.last_beat = 1, time.monotonic() - 5  # it sent heartbeats, then went silent: hung
        # a process in an uninterruptible call does not die at SIGKILL until the call returns; the
        # first kill is held back to stand for that (the process itself is real, and waited for)
        real_kill = sup._kill
        monkeypatch.setattr(sup, "_kill", lambda child, sig=None: None)
        t0 = time.monotonic()
        assert sup.check() == []
        took = time.monotonic() - t0
        assert took < 2.0, f"check() blocked {took:.1f} s on a child that did not die"
        assert c.proc.poll() is None and c.killing and c.state == "killing"
        assert sup.status()["render"]["state"] == "killing"
        # the call returns (the kill lands): the next check sees it gone and schedules the restart
        monkeypatch.setattr(sup, "_kill", real_kill)
        sup.check()
        deadline = time.monotonic() + 5
        while c.proc is not None and time.monotonic() < deadline:
            time.sleep(0.05)
            sup.check()
        assert c.proc is None and c.state == "restarting" and c.restarts == 1 and not c.killing
    finally:
        if c.proc is not None and c.proc.poll() is None:
            c.proc.kill()
            c.proc.wait()
        sup._logf.close()
