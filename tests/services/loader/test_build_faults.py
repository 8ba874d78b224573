"""`pcvr build` under faults: SIGKILL at many moments of a build, and a file system that fills up.

A build writes under a hidden ``.NAME.partial-PID`` tree and renames it into place only when
meta.json (written last) is there, so whatever moment a build dies at, the target is either absent
or a whole dataset, and the next build sweeps the dead build's tree.
"""

from __future__ import annotations

import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from protocol.dataset import DatasetError, open_dataset
from services.loader.build import build_dataset
from services.loader.info import check_report

from .las_fixtures import terrain_xyz, write_las

ROOT = Path(__file__).resolve().parents[3]


def _pcvr_build(*args: str, **kwargs) -> subprocess.Popen:
    """`pcvr build` from this checkout (PYTHONPATH), whichever worktree the tests run in."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "services.launcher.cli", "build", *args, "--quiet"]
    return subprocess.Popen(cmd, env=env, cwd=ROOT, **kwargs)


def _partials(out: Path) -> list[Path]:
    return list(out.parent.glob(f".{out.name}.partial-*"))


def _has(out: Path, pattern: str) -> bool:
    return any(p.stat().st_size > 0 for p in out.parent.glob(f".{out.name}.partial-*/{pattern}") if p.exists())


@pytest.fixture(scope="module")
def cloud(tmp_path_factory) -> Path:
    """Big enough that the out-of-core build (150M limit) spends a couple of seconds in each phase."""
    return write_las(tmp_path_factory.mktemp("cloud") / "c.las", terrain_xyz(1_200_000, seed=21))


def test_a_build_killed_at_any_moment_never_leaves_a_complete_looking_dataset(tmp_path, cloud):
    seed = random.randrange(1 << 30)
    delay = random.Random(seed).uniform(0.0, 1.5)
    # what the build has on disk when the kill comes: the moment's trigger, then a wait after it
    moments = {
        "partial tree made": (lambda out: bool(_partials(out)), 0.0),
        "bucket fragment spilled": (lambda out: _has(out, "_spill/f*-*.raw"), 0.0),
        "subtree written": (lambda out: _has(out, "points/b*.arrow"), 0.0),
        "hierarchy written": (lambda out: _has(out, "hierarchy.arrow"), 0.0),
        f"{delay:.2f} s in (seed {seed})": (lambda out: bool(_partials(out)), delay),
    }
    # moments a kill may come after the build's final rename (the build takes about a second)
    may_be_done = {"hierarchy written", f"{delay:.2f} s in (seed {seed})"}
    mid_build = 0
    small = write_las(tmp_path / "small.las", terrain_xyz(2000, seed=1))
    for name, (reached, wait) in moments.items():
        out = tmp_path / "d.pcvr"
        proc = _pcvr_build(str(cloud), "-o", str(out), "--memory-limit", "150M")
        deadline = time.monotonic() + 60
        while not reached(out) and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.002)
        time.sleep(wait)
        proc.send_signal(signal.SIGKILL)
        rc = proc.wait(30)
        if out.exists():
            # only a build that got as far as its final rename may leave the target, and then whole
            assert rc == 0 or name in may_be_done, f"{name}: the target appeared mid-build"
            report = check_report(str(out))
            assert not report.problems, f"{name}: the target is not a whole dataset: {report.problems}"
        else:
            mid_build += rc == -signal.SIGKILL
            with pytest.raises(DatasetError):
                open_dataset(out)
        build_dataset([str(small)], str(out), force=True)  # the next build of the same target
        assert not _partials(out), f"{name}: the next build must sweep the killed build's partial tree"
        with open_dataset(out) as ds:
            assert ds.meta.point_count == 2000, name
        assert not check_report(str(out)).problems, name
        for p in tmp_path.glob(".d.pcvr.*"):
            raise AssertionError(f"{name}: {p.name} left beside the target")
        shutil.rmtree(out)
    assert mid_build >= 4, f"only {mid_build} of {len(moments)} kills landed while the build was running"


def _mount_tmpfs(path: Path, size: str) -> None:
    path.mkdir()
    assert os.geteuid() == 0, "the full-disk test mounts a tmpfs and needs root (the test suite runs as root)"
    proc = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)], capture_output=True)
    assert proc.returncode == 0, f"could not mount a {size} tmpfs on {path}: {proc.stderr.decode().strip()}"


@pytest.mark.parametrize("memory_limit", ["1G", "150M"], ids=["in_memory", "out_of_core"])
def test_a_full_disk_gives_one_sentence_and_leaves_nothing(tmp_path, cloud, memory_limit):
    disk = tmp_path / "disk"
    _mount_tmpfs(disk, "2M")
    try:
        out = disk / "d.pcvr"
        proc = _pcvr_build(
            str(cloud), "-o", str(out), "--memory-limit", memory_limit, stdout=subprocess.PIPE, stderr=subprocess.PIPE
        )
        _, err = proc.communicate(timeout=60)
        err = err.decode()
        lines = err.strip().splitlines()
        assert proc.returncode == 2, err
        assert len(lines) == 1 and "Traceback" not in err, err
        assert str(out) in lines[0] and "disk is full" in lines[0] and "no space left" in lines[0].lower(), lines[0]
        assert list(disk.iterdir()) == [], "a build that ran out of disk must leave nothing behind"
    finally:
        subprocess.run(["umount", str(disk)], check=True)
