"""The Qt panel, offscreen, against a real run: a widget per config key, edits reach the run,
refusals show the server's sentence, stats fill in, polling never blocks the GUI thread."""

from __future__ import annotations

import socket
import time

import pytest
from PySide6.QtWidgets import QCheckBox, QComboBox, QDoubleSpinBox, QGroupBox, QLineEdit, QSpinBox

from protocol import config as cfg
from services.launcher.client import Client
from services.ui.app import wait_for
from services.ui.model import PanelModel, form_groups
from services.ui.panel import ControlPanel

EDITOR = {"check": QCheckBox, "combo": QComboBox, "spin_int": QSpinBox, "spin_float": QDoubleSpinBox, "text": QLineEdit}


@pytest.fixture
def panel(qapp, run, tmp_path):
    model = PanelModel.attach(run["info"].run_dir, timeout=10)
    p = ControlPanel(model, shots_dir=tmp_path / "shots", interval_ms=200)
    p.start()
    assert wait_for(lambda: p.snapshot is not None, 30), p.errors
    yield p
    p.close()
    model.close()


def value(run, name):
    return run["client"].config_get(name).value


def test_a_widget_per_config_key_with_help_as_tooltip(panel):
    form = panel.config.form
    assert set(form.editors) == set(cfg.BY_NAME)
    for key in cfg.KEYS:
        ed = form.editors[key.name]
        assert isinstance(ed, EDITOR[ed.property("kind")]), key.name
        assert key.help in ed.toolTip() and key.help in form.labels[key.name].toolTip()
        if key.kind is bool:
            assert isinstance(ed, QCheckBox)
        elif key.choices:
            assert isinstance(ed, QComboBox) and [ed.itemData(i) for i in range(ed.count())] == list(key.choices)
        elif key.lo is not None and key.hi is not None:
            assert isinstance(ed, (QSpinBox, QDoubleSpinBox)) and (ed.minimum(), ed.maximum()) == (key.lo, key.hi)
    titles = [b.title() for b in form.findChildren(QGroupBox)]
    for title, keys in form_groups():
        box = form.groups[title]
        assert title in titles and all(box.isAncestorOf(form.editors[k.name]) for k in keys)


def test_the_form_shows_the_runs_values(panel, run):
    values, form = run["client"].config_get().values, panel.config.form
    assert form.value("dynamic_budget") is False is values["dynamic_budget"]
    for name in ("budget", "edl.strength", "color_scheme", "msaa", "hidden_mesh"):
        assert form.value(name) == values[name], name
    assert form.value("elevation.min") == ""  # NaN: automatic


def test_toggling_a_checkbox_sends_the_change(panel, run, restore):
    cb = panel.config.form.editors["round_points"]
    before = value(run, "round_points")
    assert cb.isChecked() is before
    cb.click()
    assert wait_for(lambda: value(run, "round_points") is (not before), 15), panel.errors
    cb.click()
    assert wait_for(lambda: value(run, "round_points") is before, 15), panel.errors


def test_a_switch_greys_its_children(panel, run, restore):
    editors = panel.config.form.editors
    ssao = editors["ssao"]
    assert not ssao.isChecked() and not editors["ssao.radius"].isEnabled()
    ssao.click()
    assert editors["ssao.radius"].isEnabled() and editors["ssao.samples"].isEnabled()
    assert wait_for(lambda: value(run, "ssao") is True, 15)


def test_combo_and_spin_boxes_send_typed_values(panel, run, restore):
    editors = panel.config.form.editors
    combo = editors["color_scheme"]
    combo.activated.emit(combo.findData("intensity"))
    editors["budget"].setValue(2_000_000)
    editors["edl.radius"].setValue(2.5)
    editors["fill.kernel"].activated.emit(editors["fill.kernel"].findData(9))
    assert wait_for(
        lambda: (
            [value(run, k) for k in ("color_scheme", "budget", "edl.radius", "fill.kernel")]
            == ["intensity", 2_000_000, 2.5, 9]
        ),
        15,
    ), panel.errors


def test_a_refused_value_shows_the_servers_sentence_not_a_traceback(panel, run, restore):
    ed = panel.config.form.editors["elevation.min"]
    ed.setText("high")
    ed.editingFinished.emit()
    want = "config key 'elevation.min' expects a number, got 'high'."
    assert wait_for(lambda: panel.statusBar().currentMessage() == want, 15), panel.errors
    assert panel.errors[-1] == want and "Traceback" not in want
    assert wait_for(lambda: ed.text() == "", 15)  # the run's value is shown again
    assert value(run, "elevation.min") is None


def test_a_change_made_elsewhere_shows_up(panel, run, restore):
    run["client"].config_set("color_scheme", "classification")
    combo = panel.config.form.editors["color_scheme"]
    assert wait_for(lambda: combo.currentData() == "classification", 15)


def test_stats_and_services_fill_in(panel, run):
    assert wait_for(lambda: len(panel.snapshot.samples) >= 3 and panel.stats.labels["points"].text() != "–", 30)
    for attr in ("fps", "cpu_ms", "gpu_ms", "nodes", "budget"):
        assert panel.stats.labels[attr].text() not in ("", "–"), attr
    assert panel.stats.labels["budget"].text() == f"{value(run, 'budget'):,}"
    t = panel.connection.services_table
    names = {t.item(r, 0).text(): t.item(r, 2).text() for r in range(t.rowCount())}
    pids = run["client"].status().services
    assert names == {n: str(s["pid"]) for n, s in pids.items()}
    assert run["info"].run_id in panel.connection.label.text()
    plot = panel.stats.plot
    assert set(plot.series) == {"cpu ms", "gpu ms", "wall ms"} and len(plot.series["cpu ms"]) >= 3
    assert plot.target == pytest.approx(1000.0 / value(run, "target_fps"))


def test_screenshot_buttons_save_pngs_and_show_thumbnails(panel):
    for eye in ("left", "right"):
        panel.screenshots.buttons[eye].click()
    thumbs = panel.screenshots.thumbs
    assert wait_for(
        lambda: all(thumbs[e].pixmap() is not None and not thumbs[e].pixmap().isNull() for e in ("left", "right")), 30
    ), panel.errors
    saved = sorted(p.name for p in panel.shots_dir.glob("*.png"))
    assert len(saved) == 2 and saved[0].split("-")[-2] == "left" and saved[1].split("-")[-2] == "right"
    assert all((panel.shots_dir / n).stat().st_size > 100 for n in saved)


def test_play_button_starts_a_head_path(panel, run):
    panel.head_path.combo.setCurrentText("flyover")
    panel.head_path.button.click()
    assert wait_for(lambda: panel.statusBar().currentMessage() == "playing head path 'flyover'", 15), panel.errors
    panel.head_path.combo.setCurrentText("/no/such/path.json")
    panel.head_path.button.click()
    assert wait_for(lambda: len(panel.errors) > 0, 15)
    assert "\n" not in panel.errors[-1] and "Traceback" not in panel.errors[-1]


def test_polling_a_dead_endpoint_never_blocks_the_gui(qapp):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    model = PanelModel(Client(endpoint=f"tcp://127.0.0.1:{port}", timeout=1.5))
    p = ControlPanel(model, interval_ms=100)
    try:
        ticks = []
        from PySide6.QtCore import QTimer

        tick = QTimer()
        tick.timeout.connect(lambda: ticks.append(time.monotonic()))
        tick.start(20)
        t0 = time.monotonic()
        p.start()
        assert time.monotonic() - t0 < 0.2  # the request went to the worker
        assert wait_for(lambda: not p.connected and p.errors, 10)
        assert p.errors[0].startswith(f"disconnected: no reply to 'status' from tcp://127.0.0.1:{port}")
        assert "disconnected" in p.connection.label.text()
        gaps = [b - a for a, b in zip(ticks, ticks[1:])]
        assert len(ticks) > 40 and max(gaps) < 0.5, max(gaps)  # the event loop kept running meanwhile
        tick.stop()
    finally:
        p.close()
        model.close()


def test_reset_button_restores_defaults_in_the_run_and_the_form(panel, run, restore):
    run["client"].config_set({"edl": False, "point_size_px": 5.0})
    form = panel.config.form
    assert wait_for(lambda: form.value("point_size_px") == 5.0 and not form.value("edl"), 15)
    panel.config.defaults_button.click()
    assert wait_for(lambda: value(run, "edl") is True and value(run, "point_size_px") == 2.0, 15), panel.errors
    assert wait_for(lambda: form.value("edl") is True and form.value("point_size_px") == 2.0, 15)
    assert value(run, "dynamic_budget") is cfg.BY_NAME["dynamic_budget"].default


def test_spin_arrows_send_one_change_when_they_rest(panel, run, restore):
    sent = []
    panel.config.form.changed.connect(lambda n, v: sent.append((n, v)))
    spin = panel.config.form.editors["point_size_max_px"]
    for _ in range(10):
        spin.stepUp()
    assert sent == []
    want = round(12.0 + 10 * spin.singleStep(), 6)
    assert wait_for(lambda: sent == [("point_size_max_px", want)], 5), sent
    assert wait_for(lambda: value(run, "point_size_max_px") == want, 15), panel.errors


def test_measure_runs_beside_the_polling(panel, run):
    box = panel.measurement
    box.frames.setValue(40)
    n = len(panel.snapshot.samples)
    box.button.click()
    assert not box.button.isEnabled() and box.label.text() == "measuring 40 frames…"
    assert wait_for(lambda: box.result is not None, 60), panel.errors
    assert len(panel.snapshot.samples) > n + 1  # polls went on while it measured
    r = box.result
    assert r.frames == 40 and r.cpu_ms["n"] == 40 and r.cpu_ms["p99"] >= r.cpu_ms["p50"] > 0
    text = box.label.text()
    assert text.startswith("40 frames, ") and " fps, " in text
    assert all(k in text for k in ("cpu ms", "gpu ms", "wall ms", "p99", "max")) and box.button.isEnabled()


def test_render_png_fills_the_panel_before_grabbing(qapp, run, tmp_path):
    from PIL import Image

    from services.ui.app import render_png

    model = PanelModel.attach(run["info"].run_dir, timeout=10)
    p = ControlPanel(model, shots_dir=tmp_path / "shots")
    try:
        out = render_png(p, tmp_path / "panel.png", polls=3, measure_frames=5)
        assert Image.open(out).size == (p.width(), p.height())
        assert len(p.snapshot.samples) == 3 and p.measurement.result.frames == 5
        for eye in ("left", "right"):
            pix = p.screenshots.thumbs[eye].pixmap()
            assert pix is not None and not pix.isNull() and pix.height() <= p.screenshots.thumbs[eye].height()
        assert not (tmp_path / "shots").exists()  # --screenshot saves no eye images
        assert p.statusBar().currentMessage() == f"connected to {model.client.endpoint}"
    finally:
        p.close()
        model.close()
