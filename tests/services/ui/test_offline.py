"""Panel pieces that need no run: a form for keys the UI has never seen, painting with gaps, a
dead service in the table, the percentile table."""

from __future__ import annotations

import numpy as np
from PySide6.QtWidgets import QCheckBox, QComboBox, QDoubleSpinBox, QLineEdit, QSpinBox

from protocol import api as A
from protocol import config as cfg
from services.launcher.client import Client
from services.ui.fmt import compact_table
from services.ui.form import ConfigForm
from services.ui.model import FrameSample, PanelModel, Snapshot
from services.ui.panel import ControlPanel
from services.ui.sparkline import Sparkline


def _image(widget) -> np.ndarray:
    """The widget's pixels (BGRA), copied while the QImage lives: a view into its bits would read
    freed memory once this returns (garbage that only sometimes looks like the picture)."""
    from PySide6.QtGui import QImage

    img = widget.grab().toImage().convertToFormat(QImage.Format_ARGB32)
    rows = np.frombuffer(img.constBits(), np.uint8).reshape(img.height(), img.bytesPerLine())
    return rows[:, : img.width() * 4].reshape(img.height(), img.width(), 4).copy()


def test_new_keys_get_widgets_without_ui_changes(qapp):
    keys = cfg.KEYS + (
        cfg.Key("bloom", bool, False, "glow around bright points"),
        cfg.Key("bloom.mode", str, "soft", "bloom kernel", choices=("soft", "hard")),
        cfg.Key("bloom.samples", int, 8, "bloom taps", lo=1, hi=32),
        cfg.Key("huge", int, 5, "beyond a QSpinBox", lo=0, hi=2**40),
        cfg.Key("label", str, "", "free text"),
    )
    form = ConfigForm(keys)
    assert set(form.editors) == {k.name for k in keys}
    assert isinstance(form.editors["bloom"], QCheckBox) and isinstance(form.editors["bloom.mode"], QComboBox)
    assert isinstance(form.editors["bloom.samples"], QSpinBox) and form.editors["bloom.samples"].maximum() == 32
    assert isinstance(form.editors["huge"], QLineEdit) and isinstance(form.editors["label"], QLineEdit)
    assert isinstance(form.editors["edl.strength"], QDoubleSpinBox)
    assert form.groups["Budget"].isAncestorOf(form.editors["bloom"])  # follows gpu_memory_points
    assert "glow around bright points" in form.editors["bloom"].toolTip()
    assert not form.editors["bloom.samples"].isEnabled()  # its switch is off
    sent = []
    form.changed.connect(lambda n, v: sent.append((n, v)))
    form.editors["bloom"].click()
    assert sent == [("bloom", True)] and form.editors["bloom.samples"].isEnabled()
    form.set_values({"bloom": False, "bloom.mode": "hard"})  # from the run: nothing is sent
    assert sent == [("bloom", True)] and form.value("bloom.mode") == "hard"


def test_sparkline_paints_series_with_gaps_and_a_target(qapp):
    s = Sparkline()
    s.resize(300, 100)
    blank = _image(s)
    s.set_data({"cpu ms": [5.0, None, 7.0, 30.0, 6.0], "gpu ms": [None, None]}, target=11.1)
    img = _image(s)
    assert s.top() >= 30.0
    assert (np.abs(img.astype(int) - blank.astype(int)).sum(axis=2) > 60).mean() > 0.01
    red = (img[..., 2] > 150) & (img[..., 1] < 90) & (img[..., 0] < 90)  # BGRA
    legend = s.fontMetrics().height() + 2
    assert red[legend:].any()  # the dashed target line itself, not the legend's red text
    for h in range(90, 110):  # wherever the line falls (font and size move it), it is crisp
        s.resize(300, h)
        img = _image(s)
        assert ((img[legend:, :, 2] > 150) & (img[legend:, :, 1] < 90) & (img[legend:, :, 0] < 90)).any(), h
    s.set_data({})
    _image(s)  # empty: still paints


def test_a_dead_service_shows_down_in_red(qapp):
    model = PanelModel(Client(endpoint="tcp://127.0.0.1:9", timeout=0.5))
    panel = ControlPanel(model)
    try:
        services = [
            {
                "name": "render",
                "alive": False,
                "pid": None,
                "niceness": None,
                "state": "restarting",
                "restarts": 2,
                "heartbeat_age_s": None,
            },
            {
                "name": "lod",
                "alive": True,
                "pid": 42,
                "niceness": 5,
                "state": "selecting",
                "restarts": 0,
                "heartbeat_age_s": 0.2,
            },
        ]
        sample = FrameSample(1.0, 10, 9.5, 3.0, 4.0, 8.0, 6.0, 12345.0, 7.0, 100000)
        status = A.StatusReply(
            run_id="r1",
            run_dir="/x/r1",
            uptime_s=3725,
            hmd="simulated",
            datasets=["/x/a.pcvr"],
            pool={},
            services={},
            config_seq=3,
            frames=10,
            recent={},
            frame={},
            head=None,
            scene={},
        )
        snap = Snapshot(status, services, [sample], cfg.defaults(), 3)
        panel.show_snapshot(snap)
        t = panel.connection.services_table
        assert t.item(0, 1).text() == "DOWN: restarting" and t.item(0, 2).text() == "–" and t.item(0, 4).text() == "2"
        assert t.item(0, 3).text() == "–" and t.item(1, 3).text() == "+5"
        assert t.item(0, 0).foreground().color().red() == 255 and t.item(1, 0).foreground().color().red() != 255
        assert "up 1:02:05" in panel.connection.label.text() and "a.pcvr" in panel.connection.label.text()
        assert panel.stats.labels["points"].text() == "12,345" and panel.stats.labels["budget"].text() == "100,000"
        assert panel.stats.labels["fps"].text() == "9.50" and panel.stats.labels["missed"].text() == "0"
    finally:
        panel.close()
        model.close()


def test_compact_table():
    d = {"n": 3, "mean": 1.0, "p50": 2.0, "p99": 3.0, "max": 4.0}
    text = compact_table(A.StatsReply(frames=3, cpu_ms=d, gpu_ms={"n": 0}, wall_ms=d))
    lines = text.splitlines()
    assert lines[0].split() == ["mean", "p50", "p99", "max"]
    assert lines[1].split() == ["cpu", "ms", "1.00", "2.00", "3.00", "4.00"] and lines[2].startswith("wall ms")
    assert len(lines) == 3  # no gpu row without samples
