"""`pcvr info URL` (and `--check`) and `pcvr export URL` on datasets served by loopback S3 (moto)
and HTTP servers; a missing object, a 403 and a refused connection are one sentence naming the URL
and exit status 2, with no secret of the environment in what is printed."""

from __future__ import annotations

import json
from pathlib import Path

import laspy
import pytest

from protocol import exit_codes
from services.launcher.cli import main
from tests.storage_servers import _moto_s3, free_port, http_server, s3_server, small_dataset  # noqa: F401

DATA = Path(__file__).resolve().parents[3] / "data"
SECRET = "pcvr-cli-secret-0a9b8c7d6e"


@pytest.fixture
def built(small_dataset):
    return small_dataset


def _pcvr(capsys, *argv) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_info_check_and_export_read_an_s3_dataset(built, s3_server, tmp_path, capsys):
    url = s3_server.upload(built, "a.pcvr")
    cache = ("--cache-dir", tmp_path / "cache", "--cache-size", "64M")
    code, out, _ = _pcvr(capsys, "info", url, "--json", *cache)
    summary = json.loads(out)
    assert code == 0 and summary["path"] == url and summary["points"] > 0
    assert summary["size_bytes"] == sum(p.stat().st_size for p in built.rglob("*") if p.is_file())
    code, out, _ = _pcvr(capsys, "info", "--check", url, *cache)
    assert code == 0 and out.startswith(f"OK: {url}:")
    fetched = s3_server.bytes_served
    code, _, _ = _pcvr(capsys, "export", url, "-o", tmp_path / "out.las", "--quiet", *cache)
    assert code == 0 and laspy.read(tmp_path / "out.las").header.point_count == summary["points"]
    assert s3_server.bytes_served - fetched < 100_000  # --check read every node: export reads the cache


def test_info_over_http_reads_footers_not_files(built, http_server, tmp_path, capsys):
    url = http_server.upload(built, "a.pcvr")
    code, out, _ = _pcvr(capsys, "info", url, "--cache-dir", tmp_path / "cache")
    assert code == 0 and url in out
    points = sum((built / "points" / p.name).stat().st_size for p in (built / "points").iterdir())
    assert http_server.bytes_served < (built / "hierarchy.arrow").stat().st_size + points / 4


@pytest.mark.parametrize("fault", ["missing", "incomplete", "denied", "refused"])
def test_faults_are_one_sentence_and_exit_2(built, http_server, tmp_path, capsys, monkeypatch, fault):
    monkeypatch.setenv("AWS_SECRET_ACCESS_KEY", SECRET)
    url = http_server.upload(built, "a.pcvr")
    if fault == "missing":
        url = f"{http_server.url}/nothing.pcvr"
    elif fault == "incomplete":
        (http_server.root / "a.pcvr" / "meta.json").unlink()
    elif fault == "denied":
        http_server.fault = lambda method, path: 403
    elif fault == "refused":
        url = f"http://127.0.0.1:{free_port()}/a.pcvr"
    want = {
        "missing": f"{url} has no meta.json",
        "incomplete": f"{url} has no meta.json",
        "denied": f"{url}/meta.json: access denied (HTTP 403)",
        "refused": f"{url}/meta.json: the connection was refused",
    }[fault]
    for argv in (("info", url), ("info", "--check", url), ("export", url, "-o", tmp_path / "x.las")):
        code, out, err = _pcvr(capsys, *argv, "--cache-dir", tmp_path / "cache")
        assert code == exit_codes.USER_ERROR, (argv, out, err)
        assert want in err and err.count("\n") == 1 and SECRET not in out + err
    assert not (tmp_path / "x.las").exists()
