"""The fork server on its own: a real server process forks a service that the asking process (a
child subreaper) adopts, waits for and reads the exit status of, with the service's output in
the log; its niceness set before it runs; a dead server is seen as such. Each case runs in a
child interpreter, since a subreaper adopts every orphan below it (pytest must not)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]

ASKER = r"""
import json, os, sys, time
from services.launcher.zygote import Zygote, become_subreaper

run_dir, log_path = sys.argv[1], sys.argv[2]
out = {"subreaper": become_subreaper()}
z = Zygote(run_dir, log_path, niceness=min(19, os.getpriority(os.PRIO_PROCESS, 0) + 5), answer_timeout=5.0)
out["before_start"] = z.spawn("interaction", 7) is None  # not started: the caller execs instead
z.start()
deadline = time.monotonic() + 120
while not z.poll_ready():
    assert time.monotonic() < deadline, "the fork server never said ready"
    time.sleep(0.05)
out["render"] = z.spawn("render", 7) is None  # render is never forked
child = z.spawn("interaction", 7)
out["pid"] = child.pid
with open(f"/proc/{child.pid}/stat") as f:
    st = f.read().rsplit(")", 1)[1].split()
out["parent"], out["niceness"], out["own_pid"] = int(st[1]), int(st[16]), os.getpid()
out["code"] = child.wait(timeout=30)
# the server serves more than one start, and a killed child reports its signal
child = z.spawn("loader", 7)
child.kill()
out["killed"] = child.wait(timeout=10)
server = z.proc.pid
z.proc.kill()
z.proc.wait()
out["after_death"] = z.spawn("lod", 7) is None and not z.alive
z.stop()
print(json.dumps(out))
"""


def test_a_forked_service_is_the_askers_child_with_its_niceness_exit_status_and_log(tmp_path):
    run_dir = tmp_path / "not-a-run"  # no run file: the service says so in the log and exits 1
    run_dir.mkdir()
    log = tmp_path / "pcvr.log"
    p = subprocess.run(
        [sys.executable, "-c", ASKER, str(run_dir), str(log)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert p.returncode == 0, p.stderr[-3000:]
    out = json.loads(p.stdout.strip().splitlines()[-1])
    assert out["subreaper"] and out["before_start"] and out["render"]
    assert out["parent"] == out["own_pid"]  # adopted: the server's middle process is gone
    assert out["niceness"] == 7
    assert out["code"] == 1  # service_main's exit status for a crash, read by waitpid
    assert out["killed"] == -9
    assert out["after_death"]
    text = log.read_text()
    assert "interaction" in text and "run.json" in text, text[-2000:]  # the service's own error, in the log
