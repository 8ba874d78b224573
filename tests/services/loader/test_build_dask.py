"""The build on a real dask.distributed LocalCluster of worker processes: the same dataset byte
for byte as the build's own threads, a worker SIGKILLed in the middle of a bucket build, and the
command line's ``--scheduler``."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from distributed import Client, LocalCluster, WorkerPlugin

from protocol.dataset import META_FILE
from services.loader.build import build_dataset
from services.loader.build.executors import SETTLE_S, DaskExecutor
from services.runtime.errors import UserError

from .las_fixtures import terrain_xyz, write_las

PCVR = str(Path(sys.executable).with_name("pcvr"))
#: forces the out-of-core path on ~300k points (the budget's floor), with several buckets
BUILD = dict(leaf_size=500, memory_limit="64M", workers=4)


def tree_digest(ds: Path) -> dict[str, str]:
    """Every file of a dataset by content; meta.json without its timings."""
    out = {}
    for p in sorted(ds.rglob("*")):
        if p.is_file():
            data = p.read_bytes()
            if p.name == META_FILE:
                meta = json.loads(data)
                meta["build"].pop("seconds")
                meta.pop("name")
                data = json.dumps(meta, sort_keys=True).encode()
            out[str(p.relative_to(ds))] = hashlib.sha1(data).hexdigest()
    return out


@pytest.fixture(scope="module")
def tiles(tmp_path_factory):
    d = tmp_path_factory.mktemp("tiles")
    return [
        str(write_las(d / "a.las", terrain_xyz(150_000, seed=1), seed=1)),
        str(write_las(d / "b.las", terrain_xyz(150_000, seed=2, base=(200_000, 0, 0)), offset=(1.0, 0, 0), seed=2)),
    ]


@pytest.fixture(scope="module")
def local_build(tiles, tmp_path_factory):
    out = tmp_path_factory.mktemp("local") / "local.pcvr"
    rep = build_dataset(tiles, str(out), **BUILD)
    assert rep.buckets >= 3, "the test needs several bucket tasks"
    return out, tree_digest(out)


@pytest.fixture(scope="module")
def cluster():
    with (
        LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, memory_limit=0, dashboard_address="127.0.0.1:0"
        ) as c,
        Client(c) as client,
    ):
        yield c, client


class KillOnce(WorkerPlugin):
    """SIGKILLs the worker process the first time any worker starts a bucket build (a marker
    file makes it once per cluster, across the restarted worker too)."""

    def __init__(self, marker: str):
        self.marker = marker

    def transition(self, key, start, finish, **kwargs):
        if finish == "executing" and "pcvr-build-bucket" in str(key):
            try:
                os.close(os.open(self.marker, os.O_CREAT | os.O_EXCL))
            except FileExistsError:
                return
            os.kill(os.getpid(), signal.SIGKILL)


def test_cluster_build_is_byte_identical_to_the_local_build(tiles, local_build, cluster, tmp_path):
    c, _ = cluster
    out = tmp_path / "dask.pcvr"
    rep = build_dataset(tiles, str(out), scheduler=c.scheduler_address, **BUILD)
    assert rep.buckets >= 3
    assert tree_digest(out) == local_build[1]


def test_a_worker_killed_mid_bucket_is_retried_and_the_output_is_unchanged(tiles, local_build, cluster, tmp_path):
    c, client = cluster
    marker = tmp_path / "killed"
    name = "kill-once"
    client.register_plugin(KillOnce(str(marker)), name=name)
    try:
        out = tmp_path / "dask.pcvr"
        build_dataset(tiles, str(out), scheduler=c.scheduler_address, **BUILD)
    finally:
        client.unregister_worker_plugin(name)
    assert marker.exists(), "no worker was killed: the test proved nothing"
    assert tree_digest(out) == local_build[1]
    client.wait_for_workers(2, timeout=30)


def test_a_build_whose_workers_keep_dying_fails_in_one_sentence_and_leaves_nothing(tiles, cluster, tmp_path):
    c, client = cluster
    marker = tmp_path / "killed"
    allowed = c.scheduler.allowed_failures
    c.scheduler.allowed_failures = 0  # the first lost worker is fatal for its task
    name = "kill-fatal"
    client.register_plugin(KillOnce(str(marker)), name=name)
    out = tmp_path / "dask.pcvr"
    try:
        with pytest.raises(UserError, match=r"^the Dask workers running build-bucket task \d+ died") as err:
            build_dataset(tiles, str(out), scheduler=c.scheduler_address, **BUILD)
    finally:
        client.unregister_worker_plugin(name)
        c.scheduler.allowed_failures = allowed
    assert "\n" not in str(err.value)
    assert marker.exists()
    assert list(tmp_path.iterdir()) == [marker], "a failed build must leave nothing behind"
    client.wait_for_workers(2, timeout=30)


def slow_or_failing(job):
    """A task of a build that fails: ``job`` is a path to write after a while, or None (fails)."""
    if job is None:
        raise ValueError("this task fails")
    time.sleep(2.0)
    Path(job).write_text("written by a task still running when the build failed")


def test_a_failed_cluster_build_returns_only_once_its_cancelled_tasks_stopped(cluster, tmp_path):
    """The build removes its partial output as soon as the run fails: a task still running on
    another worker would write into it afterwards, and leave that behind."""
    c, _ = cluster
    late = tmp_path / "late"
    executor = DaskExecutor(c.scheduler_address)
    try:
        t0 = time.monotonic()
        with pytest.raises(ValueError, match="this task fails"):
            for _ in executor.run(slow_or_failing, [str(late), None]):
                pass
        assert late.exists(), "the run returned while one of its tasks was still running"
        assert time.monotonic() - t0 < SETTLE_S
    finally:
        executor.close()


def test_the_command_line_builds_on_a_cluster_and_prints_its_dashboard(tiles, local_build, cluster, tmp_path):
    c, _ = cluster
    out = tmp_path / "cli.pcvr"
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[3]))
    cmd = [PCVR, "build", *tiles, "-o", str(out), "--scheduler", c.scheduler_address, "--leaf-size", "500"]
    cmd += ["--memory-limit", "64M", "--workers", "4"]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=180)
    assert r.returncode == 0, r.stderr
    assert "Dask dashboard at http://127.0.0.1:" in r.stderr
    assert tree_digest(out) == local_build[1]


def test_a_malformed_local_scheduler_is_one_sentence(tiles, tmp_path):
    with pytest.raises(UserError, match=r"^--scheduler local:x: expected local:N"):
        build_dataset(tiles, str(tmp_path / "x.pcvr"), scheduler="local:x", **BUILD)
    assert list(tmp_path.iterdir()) == []
