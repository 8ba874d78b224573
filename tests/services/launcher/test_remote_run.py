"""`pcvr run s3://bucket/x.pcvr`: a whole run on a dataset in moto's S3 on loopback streams its
nodes by byte range through the block cache, draws, and keeps every secret of the environment
out of its log (a second open served by the cache: tests/protocol/test_storage.py)."""

from __future__ import annotations

from pathlib import Path

from protocol import exit_codes
from services.launcher.cli import main
from tests.live_run import start_run, stop_run, until, wait_drawn
from tests.storage_servers import _moto_s3, free_port, s3_server, small_dataset  # noqa: F401

SECRET = "pcvr-run-secret-5e6f7a8b9c"


def test_a_run_streams_an_s3_dataset_by_range_and_logs_no_secret(tmp_path_factory, s3_server, small_dataset):
    url = s3_server.upload(small_dataset, "autzen.pcvr")
    cache = tmp_path_factory.mktemp("cache")
    env = dict(s3_server.environment(), AWS_SECRET_ACCESS_KEY=SECRET)
    proc, info, client, _ = start_run(
        url, tmp_path_factory.mktemp("runs"), "--cache-dir", str(cache), "--cache-size", "256M", env_extra=env
    )
    try:
        wait_drawn(client, info)
        # render draws what the loader read before the loader's next heartbeat carries its counters
        until(
            lambda: (lambda c: c.get("nodes", 0) > 0 and c.get("remote_bytes_fetched", 0) > 0)(
                client.status().services["loader"]["counters"]
            ),
            10,
            "the loader's counters to show the nodes it fetched",
        )
    finally:
        stop_run(proc, info)
    points = [(path, rng) for method, path, rng in s3_server.served if "/points/" in path]
    assert points and all(rng for _, rng in points)  # byte ranges, never a whole points file
    assert any(p.is_file() for p in cache.iterdir())  # the blocks stayed for the next run
    log = (Path(info.run_dir) / "pcvr.log").read_text()
    assert f"cloud 0: {url}" in log and SECRET not in log


def test_a_run_on_an_unreachable_url_is_one_sentence_and_exit_2(tmp_path, capsys):
    url = f"http://127.0.0.1:{free_port()}/x.pcvr"
    code = main(["run", url, "--run-base", str(tmp_path), "--cache-dir", str(tmp_path / "cache")])
    err = capsys.readouterr().err
    assert (
        code == exit_codes.USER_ERROR
        and err == f"pcvr run: {url}/meta.json: the connection was refused (is the server running?).\n"
    )
    assert not any(tmp_path.glob("*/run.json"))  # nothing started
