"""The panel's boxes without a run: each button emits its box's signal, and the panel turns each
signal into the client request it stands for (a recording stand-in for the socket API client)."""

from __future__ import annotations

import pytest

from protocol import api as A
from protocol import config as cfg
from services.ui.actions import HeadPathBox, MeasureBox, ScreenshotBox, ShutdownButton
from services.ui.app import wait_for
from services.ui.connection import ConnectionBox
from services.ui.form import ConfigPane
from services.ui.model import PanelModel
from services.ui.panel import ControlPanel

STATS = A.StatsReply(
    frames=40,
    fps=90.0,
    missed_vsyncs=0,
    **{
        k: {"n": 40, "mean": 2.0, "p50": 2.0, "p95": 3.0, "p99": 3.5, "max": 4.0}
        for k in ("cpu_ms", "gpu_ms", "wall_ms")
    },
)


def _png() -> bytes:
    from PySide6.QtCore import QBuffer, QByteArray, QIODevice
    from PySide6.QtGui import QColor, QImage

    img = QImage(64, 48, QImage.Format_RGB32)
    img.fill(QColor("#3366aa"))
    data = QByteArray()
    buf = QBuffer(data)
    buf.open(QIODevice.WriteOnly)
    img.save(buf, "PNG")
    return bytes(data)


class Calls(list):
    """Every request any client made, in order, as (request, args...); ``client`` is the client class."""

    client: type


@pytest.fixture
def calls(monkeypatch) -> Calls:
    made = Calls()
    png = _png()

    class RecordingClient:
        endpoint, timeout, info, key_file = "tcp://127.0.0.1:9", 1.0, None, None

        def __init__(self, *_args, **_kwargs):
            pass

        def path_play(self, path="orbit", *, speed=1.0, loop=True):
            made.append(("path_play", path, speed, loop))
            return A.PathPlayReply(path=path, duration_s=10.0, loop=loop)

        def screenshot(self, eye="left", path=None):
            made.append(("screenshot", eye))
            return png

        def stats(self, frames=90, past=False):
            made.append(("stats", frames))
            return STATS

        def config_set(self, key, value=None):
            made.append(("config_set", key, value))
            changes = key if isinstance(key, dict) else {key: value}
            return A.ConfigSetReply(changed=changes, seq=2)

        def config_get(self, key=None):
            made.append(("config_get",))
            return A.ConfigGetReply(values=cfg.defaults(), seq=2)

        def shutdown(self):
            made.append(("shutdown",))
            return A.ShutdownReply(stopping=True)

        def close(self):
            pass

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.close()

    monkeypatch.setattr("services.ui.model.Client", RecordingClient)  # measure opens a client of its own
    made.client = RecordingClient
    return made


@pytest.fixture
def panel(qapp, calls, tmp_path):
    model = PanelModel(calls.client())
    p = ControlPanel(model, shots_dir=tmp_path / "shots")
    yield p
    p.close()
    model.close()


def spy(signal) -> list[tuple]:
    got: list[tuple] = []
    signal.connect(lambda *args: got.append(args))
    return got


def test_each_box_emits_its_signal_when_its_button_is_clicked(qapp, tmp_path):
    head = HeadPathBox()
    played = spy(head.play_requested)
    head.combo.setCurrentText("flyover")
    head.speed.setValue(2.5)
    head.loop.setChecked(False)
    head.button.click()
    assert played == [("flyover", 2.5, False)]
    head.combo.setCurrentText("  ")
    head.button.click()
    assert played[-1] == ("orbit", 2.5, False)  # an empty path plays the orbit

    shots = ScreenshotBox(tmp_path)
    eyes = spy(shots.screenshot_requested)
    shots.buttons["right"].click()
    shots.buttons["left"].click()
    assert eyes == [("right",), ("left",)] and shots.label.text() == f"saved under {tmp_path}"

    measure = MeasureBox()
    frames = spy(measure.measure_requested)
    measure.frames.setValue(40)
    measure.button.click()
    assert frames == [(40,)] and not measure.button.isEnabled() and measure.label.text() == "measuring 40 frames…"
    measure.show_result(STATS)
    assert measure.button.isEnabled() and measure.result is STATS
    assert measure.label.text().startswith("40 frames, 90.0 fps, 0 missed vsyncs\n")

    stop = ShutdownButton()
    stops = spy(stop.shutdown_requested)
    stop.click()
    assert stops == [] and stop.text() == "Click again to stop every service"
    stop.click()
    assert stops == [()]

    conn = ConnectionBox()
    again = spy(conn.reconnect_requested)
    conn.reconnect_button.click()
    assert again == [()]

    pane = ConfigPane()
    resets, changes = spy(pane.reset_requested), spy(pane.changed)
    pane.defaults_button.click()
    pane.form.editors["round_points"].click()
    assert resets == [()] and changes == [("round_points", not cfg.BY_NAME["round_points"].default)]


def test_the_panel_turns_each_click_into_its_request(panel, calls):
    def answered(request):
        return wait_for(
            lambda: (
                any(c[0] == request for c in calls) and panel.runner.pending == 0 and panel.measure_runner.pending == 0
            ),
            10,
        )

    panel.head_path.combo.setCurrentText("flyover")
    panel.head_path.speed.setValue(2.0)
    panel.head_path.button.click()
    assert answered("path_play") and calls[-1] == ("path_play", "flyover", 2.0, True), panel.errors
    assert panel.statusBar().currentMessage() == "playing head path 'flyover'"

    panel.screenshots.buttons["right"].click()
    assert answered("screenshot") and calls[-1] == ("screenshot", "right"), panel.errors
    saved = list(panel.shots_dir.glob("*-right-001.png"))
    assert len(saved) == 1 and panel.statusBar().currentMessage() == f"saved {saved[0]}"
    thumbs = panel.screenshots.thumbs
    assert not thumbs["right"].pixmap().isNull() and thumbs["left"].pixmap().isNull()

    panel.measurement.frames.setValue(40)
    panel.measurement.button.click()
    assert answered("stats") and calls[-1] == ("stats", 40), panel.errors
    assert panel.measurement.result == STATS and panel.measurement.button.isEnabled()

    panel.config.form.editors["round_points"].click()
    want = not cfg.BY_NAME["round_points"].default
    assert answered("config_set") and calls[-1] == ("config_set", "round_points", want), panel.errors
    assert panel.statusBar().currentMessage() == f"round_points = {want}"

    del calls[:]
    panel.config.defaults_button.click()
    assert answered("config_get") and [c[0] for c in calls] == ["config_set", "config_get"], panel.errors
    assert set(calls[0][1]) == set(cfg.BY_NAME)  # every key in one request
    assert panel.statusBar().currentMessage() == "every setting is back to its default"

    panel.shutdown_button.click()
    wait_for(lambda: False, 0.2)
    assert not any(c[0] == "shutdown" for c in calls)  # the first click only arms it
    panel.shutdown_button.click()
    assert answered("shutdown") and calls[-1] == ("shutdown",), panel.errors
    assert panel.statusBar().currentMessage() == "pcvr is shutting down" and panel.errors == []
