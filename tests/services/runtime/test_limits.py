"""A command opens a thousand points files under a desktop session's soft limit."""

import resource
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
OPEN_MANY = """
import os, sys, tempfile
if sys.argv[1] == "raise":
    from services.runtime.limits import raise_open_file_limit
    raise_open_file_limit()
d = tempfile.mkdtemp()
fds = [os.open(os.path.join(d, str(i)), os.O_CREAT | os.O_RDONLY) for i in range(300)]
print(len(fds))
"""


def _low_soft_limit():
    hard = resource.getrlimit(resource.RLIMIT_NOFILE)[1]
    resource.setrlimit(resource.RLIMIT_NOFILE, (128, hard))


def _run(mode: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", OPEN_MANY, mode], cwd=ROOT, capture_output=True, text=True, preexec_fn=_low_soft_limit
    )


def test_the_soft_limit_is_raised_to_the_hard_one():
    assert resource.getrlimit(resource.RLIMIT_NOFILE)[1] >= 512, "the test needs a hard limit above 300 files"
    assert "Too many open files" in _run("keep").stderr
    raised = _run("raise")
    assert raised.returncode == 0 and raised.stdout.strip() == "300"


def test_a_command_runs_under_the_raised_limit(tmp_path):
    code = (
        "import resource, sys, services.launcher.cli as c\n"
        "assert c.main(['synth', sys.argv[1], '--points', '10', '--quiet']) == 0\n"
        "print(resource.getrlimit(resource.RLIMIT_NOFILE)[0])"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code, str(tmp_path / "t.las")],
        cwd=ROOT,
        capture_output=True,
        text=True,
        preexec_fn=_low_soft_limit,
        check=True,
    )
    assert int(proc.stdout.split()[-1]) == resource.getrlimit(resource.RLIMIT_NOFILE)[1]
