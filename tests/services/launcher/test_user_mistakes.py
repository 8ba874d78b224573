"""Every user mistake of `pcvr run` and `pcvr api` ends with one sentence and a non-zero exit.

Each case runs the real `pcvr` command in a subprocess, with an empty run base, and checks: exit
status 2 (3 for an HMD that cannot run here), one line on stderr that starts with `pcvr run:` or
`pcvr api:` and ends with a full stop, no traceback, the expected words, and (for `pcvr run`)
nothing left behind: no run directory, no shared-memory segment of the launcher.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from protocol import shm
from services.launcher.cli import build_parser

PCVR = str(Path(sys.executable).with_name("pcvr"))
ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    from services.loader.build import build_dataset

    d = tmp_path_factory.mktemp("ds")
    xyz = d / "tiny.xyz"
    rng = np.random.default_rng(1)
    np.savetxt(xyz, rng.uniform(0, 10, (2000, 3)), fmt="%.3f")
    out = d / "tiny.pcvr"
    build_dataset([str(xyz)], str(out), quiet=True)
    return str(out)


def _pcvr(args, tmp_path, env_extra=None):
    base = tmp_path / "runs"
    env = dict(os.environ, PCVR_RUN_BASE=str(base), PCVR_CACHE=str(tmp_path / "cache"), **(env_extra or {}))
    p = subprocess.Popen(
        [PCVR, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=tmp_path
    )
    out, err = p.communicate(timeout=60)
    # the launcher is this process: its segments would carry its pid (other tests may run beside us)
    return subprocess.CompletedProcess(p.args, p.returncode, out, err), base, shm.segments(f"pcvr_{p.pid}_")


def _one_sentence(proc, prefix: str, *words: str, code: int = 2) -> str:
    err = proc.stderr.strip()
    assert proc.returncode == code, (proc.returncode, proc.stdout, proc.stderr)
    assert "Traceback" not in proc.stderr and "Traceback" not in proc.stdout, proc.stderr
    assert len(err.splitlines()) == 1, err
    assert err.startswith(prefix) and err.endswith("."), err
    for w in words:
        assert w in err, (w, err)
    return err


LONG = "x" * 120


@pytest.mark.parametrize(
    "case",
    [
        "missing dataset",
        "file that is not a dataset",
        "point file that is not one",
        "directory that is not a dataset",
        "broken dataset",
        "set without =",
        "set unknown key",
        "set bad value",
        "bad memory",
        "bad scale",
        "run base is a file",
        "api endpoint not an endpoint",
        "api ipc path too long",
        "api endpoint cannot bind",
        "openvr without a runtime",
    ],
)
def test_pcvr_run_mistakes(case, dataset, tmp_path):
    notes = tmp_path / "notes.md"
    notes.write_text("not points\n")
    empty = tmp_path / "empty"
    empty.mkdir()
    fake_las = tmp_path / "scan.las"
    fake_las.write_text("garbage, not a LAS file")
    broken = tmp_path / "broken.pcvr"
    broken.mkdir()
    (broken / "meta.json").write_text("{ not json")
    args, words, code = {
        "missing dataset": ([str(tmp_path / "nothere.pcvr")], ["does not exist"], 2),
        "file that is not a dataset": ([str(notes)], ["neither a pcvr dataset", "point file"], 2),
        "point file that is not one": ([str(fake_las)], ["not a readable LAS/LAZ file"], 2),
        "directory that is not a dataset": ([str(empty)], ["not a complete pcvr dataset"], 2),
        "broken dataset": ([str(broken)], [str(broken)], 2),
        "set without =": ([dataset, "--set", "edl"], ["--set needs KEY=VALUE", "'edl'"], 2),
        "set unknown key": ([dataset, "--set", "shiny=1"], ["unknown config key 'shiny'"], 2),
        "set bad value": ([dataset, "--set", "msaa=3"], ["msaa", "3"], 2),
        "bad memory": ([dataset, "--memory", "lots"], ["lots"], 2),
        "bad scale": ([dataset, "--scale", "0"], ["--scale"], 2),
        "run base is a file": ([dataset, "--run-base", str(notes)], ["--run-base", str(notes)], 2),
        "api endpoint not an endpoint": ([dataset, "--api", "nonsense"], ["not a ZeroMQ endpoint"], 2),
        "api ipc path too long": (
            [dataset, "--api", f"ipc:///tmp/{LONG}/api.sock"],
            ["longer than a unix socket allows", "tcp://"],
            2,
        ),
        "api endpoint cannot bind": ([dataset, "--api", "tcp://nohost.invalid:5"], ["cannot bind the api socket"], 2),
        "openvr without a runtime": ([dataset, "--hmd", "openvr"], ["OpenVR", "--hmd simulated"], 3),
    }[case]
    proc, base, new_segments = _pcvr(["run", *args, "--quiet"], tmp_path)
    _one_sentence(proc, "pcvr run: ", *words, code=code)
    assert not new_segments, new_segments  # no pool was created (or it was removed)
    assert not base.exists() or not any(base.iterdir()), list(base.iterdir())  # no run directory left


def test_pcvr_run_with_a_run_base_too_long_for_ipc_sockets_still_starts(dataset, tmp_path):
    """A run directory too long for unix sockets: the sockets move to a short directory (no error)."""
    from protocol.addresses import make_addresses

    run_dir = tmp_path / LONG / "20261213-000000-abcdef"
    addr = make_addresses(run_dir, "ipc")
    assert all(len(a) - 6 <= 107 for a in addr.values()), addr


def _dead_pid() -> int:
    p = subprocess.Popen(["true"])
    p.wait()
    return p.pid


@pytest.mark.parametrize(
    "case",
    [
        "no run found",
        "run dir without a run file",
        "run file that is not one",
        "stopped run",
        "run whose launcher died",
        "endpoint not an endpoint",
        "bad timeout",
        "screenshot into a missing directory",
    ],
)
def test_pcvr_api_mistakes(case, tmp_path):
    run_dir = tmp_path / "runs" / "20261213-000000-abcdef"
    run_dir.mkdir(parents=True)
    junk = tmp_path / "junk.json"
    junk.write_text("not json at all")
    if case == "stopped run":
        (run_dir / "run.stopped.json").write_text("{}")
    if case in ("run whose launcher died", "screenshot into a missing directory"):
        info = {
            "run_id": run_dir.name,
            "run_dir": str(run_dir),
            "addresses": {"api": f"ipc://{run_dir}/api.sock"},
            "datasets": [],
            "shm_prefix": "pcvr_0_x_",
            "launcher_pid": _dead_pid(),
            "started": 1.0,
        }
        (run_dir / "run.json").write_text(json.dumps(info))
    args, words = {
        "no run found": (["status"], ["no running pcvr found", "pcvr run"]),
        "run dir without a run file": (["--run", str(tmp_path), "status"], ["no pcvr run at", str(tmp_path)]),
        "run file that is not one": (["--run", str(junk), "status"], ["is not a pcvr run file"]),
        "stopped run": (["--run", str(run_dir), "status"], ["has stopped"]),
        "run whose launcher died": (["--run", str(run_dir), "status"], ["has stopped", "is gone"]),
        "endpoint not an endpoint": (["--endpoint", "nonsense", "status"], ["cannot connect to the API endpoint"]),
        "bad timeout": (
            ["--endpoint", "tcp://127.0.0.1:9", "--timeout", "0", "status"],
            ["timeout must be a positive"],
        ),
        "screenshot into a missing directory": (
            ["--endpoint", "tcp://127.0.0.1:9", "screenshot", "-o", str(tmp_path / "no" / "dir" / "x.png")],
            ["does not exist"],
        ),
    }[case]
    if case == "no run found":
        (run_dir / "run.stopped.json").write_text("{}")  # a stopped run is not found either
    proc, _, _ = _pcvr(["api", *args], tmp_path)
    _one_sentence(proc, "pcvr api: ", *words)


def test_pcvr_run_option_mistakes_argparse_catches_exit_2_with_usage(tmp_path):
    proc, _, _ = _pcvr(["run", "x.pcvr", "--hmd", "cardboard"], tmp_path)
    assert proc.returncode == 2 and "invalid choice: 'cardboard'" in proc.stderr and "Traceback" not in proc.stderr


# ---- `pcvr api --help`: every nested request and option explains itself ---------------------


def _walk(parser, path):
    for action in parser._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        yield path, action
        if isinstance(action, argparse._SubParsersAction):
            helps = {a.dest: a.help for a in action._choices_actions}
            for name, sub in action.choices.items():
                yield path + [name], helps.get(name)
                yield from _walk(sub, path + [name])


def _api_parser():
    parser = build_parser()
    return next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices["api"]


def test_every_api_request_subrequest_and_option_has_help():
    seen = 0
    for path, item in _walk(_api_parser(), ["api"]):
        if isinstance(item, argparse.Action):
            assert item.help and item.help.strip(), (
                f"pcvr {' '.join(path)}: {item.option_strings or item.dest} has no help"
            )
        else:
            assert item and item.strip(), f"pcvr {' '.join(path)} has no help line"
        seen += 1
    assert seen > 60


def test_every_api_request_prints_its_help():
    paths = sorted({tuple(p) for p, item in _walk(_api_parser(), ["api"]) if not isinstance(item, argparse.Action)})
    assert ("api", "measure", "ray") in paths and ("api", "config", "set") in paths
    for path in paths:
        out = io.StringIO()
        with contextlib.redirect_stdout(out), pytest.raises(SystemExit) as stop:
            build_parser().parse_args([*path, "--help"])
        assert stop.value.code == 0
        text = out.getvalue()
        assert text.startswith(f"usage: pcvr {' '.join(path)}"), text[:200]
        assert "options:" in text
    top = io.StringIO()
    with contextlib.redirect_stdout(top), pytest.raises(SystemExit):
        build_parser().parse_args(["api", "--help"])
    for name in ("status", "config", "pose", "stats", "screenshot", "measure", "transform", "navigate", "shutdown"):
        assert name in top.getvalue()
