"""Fixtures for the control panel tests: offscreen Qt, and a real pcvr run to attach to.

QT_QPA_PLATFORM is set before anything imports Qt. One run (autzen_trim, simulated Vive at scale
0.15, dynamic budget off so the budget is the configured one) serves the ui tests; package scope,
so it does not keep rendering while the rest of the suite runs. The teardown stops it with SIGTERM
and checks it exits cleanly. Tests that change config put the values back, so order does not matter.
"""

from __future__ import annotations

import os

os.environ["QT_QPA_PLATFORM"] = "offscreen"

import signal
from pathlib import Path

import pytest

from protocol import config as cfg
from tests import live_run
from tests.live_run import ROOT, until  # noqa: F401  (until: used by the ui tests)


@pytest.fixture(scope="package")
def dataset(tmp_path_factory) -> str:
    return live_run.build_autzen(tmp_path_factory, "uidata")


def start_run(dataset: str, base: Path):
    """(process, info, client) of a run as the ui tests want it (no hang timeout override)."""
    proc, info, client, _ = live_run.start_run(dataset, base, hang_timeout=None, first_frames_s=90)
    return proc, info, client


def stop_run(proc, info) -> int:
    """SIGTERM, and the exit code (the caller checks it)."""
    return live_run.stop_run(proc, info, sig=signal.SIGTERM, check=False)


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
    before = run["client"].config_get().values
    yield
    now = run["client"].config_get().values
    back = {k: ("nan" if before[k] is None else before[k]) for k in cfg.BY_NAME if now.get(k) != before.get(k)}
    if back:
        run["client"].config_set(back)


@pytest.fixture(scope="session")
def qapp():
    from services.ui.app import application

    return application()
