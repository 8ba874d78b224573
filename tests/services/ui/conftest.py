"""Fixtures for the control panel tests: offscreen Qt, and a real pcvr run to attach to.

QT_QPA_PLATFORM is set before anything imports Qt. One run (autzen_trim, simulated Vive at scale
0.15, dynamic budget off so the budget is the configured one) serves the ui tests; package scope,
so it does not keep rendering while the rest of the suite runs. The teardown stops it with SIGTERM
and checks it exits cleanly. Tests that change config put the values back, so order does not matter.
"""
from __future__ import annotations

import os

os.environ["QT_QPA_PLATFORM"] = "offscreen"

import signal  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

from protocol import config as cfg  # noqa: E402
from protocol.addresses import find_runs  # noqa: E402
from services.launcher.client import ApiError, Client  # noqa: E402

ROOT = Path(__file__).resolve().parents[3]


def until(pred, timeout: float, what: str, step: float = 0.2):
    deadline = time.monotonic() + timeout
    last = None
    while time.monotonic() < deadline:
        try:
            last = pred()
            if last:
                return last
        except ApiError:
            pass
        time.sleep(step)
    raise AssertionError(f"timed out waiting for {what} (last: {last!r})")


@pytest.fixture(scope="package")
def dataset(tmp_path_factory) -> str:
    from services.loader.build import build_dataset
    out = tmp_path_factory.mktemp("uidata") / "autzen.pcvr"
    build_dataset([str(ROOT / "data" / "autzen_trim.laz")], str(out), leaf_size=10000)
    return str(out)


def start_run(dataset: str, base: Path):
    env = dict(os.environ, PCVR_RUN_BASE=str(base))
    proc = subprocess.Popen([sys.executable, "-m", "services.launcher.cli", "run", dataset, "--scale", "0.15",
                             "--quiet", "--memory", "64M", "--set", "dynamic_budget=off"],
                            cwd=ROOT, env=env, start_new_session=True)
    def started():
        if proc.poll() is not None:
            raise AssertionError(f"pcvr run exited with status {proc.returncode} before writing its run file")
        return next((r for r in find_runs(base) if r.launcher_pid == proc.pid), None)
    info = until(started, 60, "the run file")
    client = Client(info, timeout=30)
    until(lambda: client.status()["frames"] > 3, 90, "first frames")
    return proc, info, client


def stop_run(proc, info) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    try:
        return proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        raise


@pytest.fixture(scope="package")
def run(dataset, tmp_path_factory):
    base = tmp_path_factory.mktemp("uiruns")
    proc, info, client = start_run(dataset, base)
    yield {"proc": proc, "info": info, "client": client, "base": base}
    client.close()
    code = stop_run(proc, info)
    log = Path(info.run_dir) / "pcvr.log"
    assert code == 0, log.read_text()[-3000:] if log.exists() else code


@pytest.fixture
def restore(run):
    """Put back every config value a test changed (compared with the run's values before it)."""
    before = run["client"].config_get()["values"]
    yield
    now = run["client"].config_get()["values"]
    back = {k: ("nan" if before[k] is None else before[k]) for k in cfg.BY_NAME if now.get(k) != before.get(k)}
    if back:
        run["client"].config_set(back)


@pytest.fixture(scope="session")
def qapp():
    from services.ui.app import application
    return application()
