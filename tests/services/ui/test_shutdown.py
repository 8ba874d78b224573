"""The shutdown button (on a run of its own): one click arms it, the second stops every service."""

from __future__ import annotations

import os

from protocol import shm
from services.ui.app import wait_for
from services.ui.model import PanelModel
from services.ui.panel import ControlPanel

from .conftest import start_run, stop_run


def test_shutdown_needs_two_clicks_and_stops_the_run_then_reconnect_finds_the_next(
    qapp, dataset, tmp_path_factory, monkeypatch
):
    base = tmp_path_factory.mktemp("sd")  # short: ipc socket paths have a length limit
    monkeypatch.setenv("PCVR_RUN_BASE", str(base))
    proc, info, client = start_run(dataset, base)
    second = None
    model = PanelModel.attach(info.run_dir, timeout=3)
    panel = ControlPanel(model, interval_ms=200)
    try:
        panel.start()
        assert wait_for(lambda: panel.connected, 30), panel.errors
        panel.shutdown_button.click()
        assert panel.shutdown_button.text() == "Click again to stop every service"
        wait_for(lambda: False, 1.0)
        assert proc.poll() is None and client.status().run_id == info.run_id
        panel.shutdown_button.click()
        assert wait_for(lambda: proc.poll() is not None, 30), "the run did not stop"
        assert proc.returncode == 0
        assert wait_for(lambda: not panel.connected, 15)
        assert panel.errors[-1].startswith("disconnected: no reply to 'status'")
        assert shm.segments(info.shm_prefix) == []
        for name, pid in info.pids.items():
            if name != "launcher":
                assert wait_for(lambda: not _alive(pid), 10), name
        # a new run in the same place: Reconnect attaches to it (the old run directory is gone)
        second = start_run(dataset, base)
        panel.connection.reconnect_button.click()
        assert wait_for(
            lambda: panel.connected and panel.snapshot is not None and panel.snapshot.status.run_id == second[1].run_id,
            30,
        ), panel.errors
        assert second[1].run_id in panel.windowTitle() and second[1].run_id in panel.connection.label.text()
        assert panel.statusBar().currentMessage().startswith(("attached to run", "connected to"))
    finally:
        panel.close()
        model.close()
        client.close()
        stop_run(proc, info)
        if second is not None:
            second[2].close()
            assert stop_run(second[0], second[1]) == 0


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True
