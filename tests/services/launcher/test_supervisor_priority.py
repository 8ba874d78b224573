"""The services but render start, and restart, at a lower CPU priority than the launcher's."""

from __future__ import annotations

import os
import time

from services.launcher.supervisor import Supervisor


def _niceness(pid: int) -> int:
    """The niceness of ``pid`` (its main thread), from /proc (readable until it is waited for)."""
    with open(f"/proc/{pid}/stat") as f:
        return int(f.read().rsplit(")", 1)[1].split()[16])


def test_the_niced_services_start_and_restart_nicer_and_render_at_the_launchers_priority(tmp_path):
    sup = Supervisor(["render", "lod"], str(tmp_path), str(tmp_path / "log"), niceness={"lod": 5}, max_restarts=5)
    own = os.getpriority(os.PRIO_PROCESS, 0)
    try:
        sup.start_all()
        render, lod = sup.children["render"], sup.children["lod"]
        assert _niceness(lod.pid) == min(own + 5, 19) and _niceness(render.pid) == own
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
        for c in sup.children.values():
            if c.proc is not None:
                c.proc.kill()
                c.proc.wait()
        sup._logf.close()
