"""The panel's actions, one widget each: head-path playback, a screenshot per eye, the timed
measurement, and shutdown.

Each sends one request the run answers after a while: the widget emits a signal with what the
user chose, and :class:`services.ui.panel.ControlPanel` sends the request and hands the answer
back to the widget's ``show_*`` method (a failure goes to the status bar).
"""

from __future__ import annotations

import time
from pathlib import Path

from PySide6.QtCore import Qt, QTimer, Signal
from PySide6.QtGui import QPixmap
from PySide6.QtWidgets import (
    QCheckBox,
    QComboBox,
    QDoubleSpinBox,
    QGridLayout,
    QHBoxLayout,
    QLabel,
    QPushButton,
    QSpinBox,
    QVBoxLayout,
    QWidget,
)

from protocol import api as A
from services.ui.fmt import measurement_text
from services.ui.model import HEAD_PATHS

EYES = ("left", "right")


def _bare(layout):
    """A widget's own layout without margins, so the widget lines up like the layout would alone."""
    layout.setContentsMargins(0, 0, 0, 0)
    return layout


class HeadPathBox(QWidget):
    """A head path (built-in or a file), its speed and loop; Play emits ``play_requested(path, speed, loop)``."""

    play_requested = Signal(str, float, bool)

    def __init__(self, parent: QWidget | None = None):
        super().__init__(parent)
        h = _bare(QHBoxLayout(self))
        self.combo = QComboBox()
        self.combo.setEditable(True)
        self.combo.addItems(HEAD_PATHS)
        self.combo.setToolTip("a built-in head path, or a JSON/CSV head path file")
        self.speed = QDoubleSpinBox()
        self.speed.setRange(0.05, 20.0)
        self.speed.setValue(1.0)
        self.speed.setSuffix("×")
        self.loop = QCheckBox("loop")
        self.loop.setChecked(True)
        self.button = QPushButton("Play head path")
        self.button.clicked.connect(self.request)
        for w in (self.combo, self.speed, self.loop, self.button):
            h.addWidget(w)

    def request(self) -> None:
        path = self.combo.currentText().strip() or "orbit"
        self.play_requested.emit(path, self.speed.value(), self.loop.isChecked())


class ScreenshotBox(QWidget):
    """A button and a thumbnail per eye; a button emits ``screenshot_requested(eye)``."""

    screenshot_requested = Signal(str)

    def __init__(self, shots_dir: Path, parent: QWidget | None = None):
        super().__init__(parent)
        v = _bare(QVBoxLayout(self))
        grid = QGridLayout()
        self.buttons: dict[str, QPushButton] = {}
        self.thumbs: dict[str, QLabel] = {}
        for col, eye in enumerate(EYES):
            b = QPushButton(f"Screenshot {eye} eye")
            b.clicked.connect(lambda _=False, e=eye: self.screenshot_requested.emit(e))
            thumb = QLabel("no screenshot yet")
            thumb.setAlignment(Qt.AlignCenter)
            thumb.setFixedSize(190, 128)
            thumb.setStyleSheet("border: 1px solid palette(mid);")
            grid.addWidget(b, 0, col)
            grid.addWidget(thumb, 1, col)
            self.buttons[eye], self.thumbs[eye] = b, thumb
        v.addLayout(grid)
        self.label = QLabel(f"saved under {shots_dir}")
        self.label.setWordWrap(True)
        v.addWidget(self.label)

    def show_screenshot(self, eye: str, png: bytes, path: Path | None) -> None:
        """The eye's PNG as its thumbnail; where it was saved (when it was) under the thumbnails."""
        pix = QPixmap()
        pix.loadFromData(png, "PNG")
        thumb = self.thumbs[eye]
        thumb.setPixmap(pix.scaled(thumb.size(), Qt.KeepAspectRatio, Qt.SmoothTransformation))
        thumb.setToolTip(str(path) if path else f"{eye} eye, {pix.width()}x{pix.height()}")
        if path:
            self.label.setText(f"{eye} eye ({pix.width()}x{pix.height()}) saved to {path}")


class MeasureBox(QWidget):
    """A frame count and Measure, which greys itself and emits ``measure_requested(frames)`` until
    :meth:`show_result` (the stats reply, kept as :attr:`result`) or :meth:`show_failed`."""

    measure_requested = Signal(int)

    def __init__(self, parent: QWidget | None = None):
        super().__init__(parent)
        v = _bare(QVBoxLayout(self))
        row = QHBoxLayout()
        self.frames = QSpinBox()
        self.frames.setRange(2, 20000)
        self.frames.setValue(300)
        self.frames.setSuffix(" frames")
        self.button = QPushButton("Measure")
        self.button.setToolTip("frame-time percentiles over the next N frames (the stats request)")
        self.button.clicked.connect(self.request)
        row.addWidget(self.frames)
        row.addWidget(self.button, 1)
        v.addLayout(row)
        self.label = QLabel("")
        self.label.setStyleSheet("font-family: monospace;")
        self.label.setTextInteractionFlags(Qt.TextSelectableByMouse)
        v.addWidget(self.label)
        self.result: A.StatsReply | None = None

    def request(self) -> None:
        frames = self.frames.value()
        self.button.setEnabled(False)
        self.label.setText(f"measuring {frames} frames…")
        self.measure_requested.emit(frames)

    def show_result(self, summary: A.StatsReply) -> None:
        self.button.setEnabled(True)
        self.result = summary
        self.label.setText(measurement_text(summary))

    def show_failed(self) -> None:
        self.button.setEnabled(True)
        self.label.setText("")


class ShutdownButton(QPushButton):
    """The first click arms it for ``ARMED_S`` seconds (its text says so); a second click within
    them emits ``shutdown_requested``."""

    shutdown_requested = Signal()
    TEXT = "Shut down pcvr…"
    ARMED_TEXT = "Click again to stop every service"
    ARMED_S = 3.0

    def __init__(self, parent: QWidget | None = None):
        super().__init__(self.TEXT, parent)
        self.setToolTip("stop every service of this run (click twice)")
        self._armed_at = 0.0
        self.clicked.connect(self._click)

    def _click(self) -> None:
        now = time.monotonic()
        if now - self._armed_at > self.ARMED_S:
            self._armed_at = now
            self.setText(self.ARMED_TEXT)
            QTimer.singleShot(int(self.ARMED_S * 1000), self, lambda: self.setText(self.TEXT))
            return
        self._armed_at = 0.0
        self.shutdown_requested.emit()
