"""The panel's actions box: head-path playback, a screenshot per eye with its thumbnail, the
frame-time measurement, and shutdown.

Why these live together: each sends one request the run answers after a while (a path starts, an
eye image is read back, N frames are measured, every service stops), so each button shows its
own result where it was pressed and a failure goes to the status bar like every other error. The
measurement has its own runner, so a long one never holds up the polling; shutdown needs a
second click within 3 s. A mix-in of :class:`services.ui.panel.ControlPanel`, which holds
``model``, ``runner``, ``measure_runner``, ``shots_dir``, ``show_info`` and ``show_error``.
"""
from __future__ import annotations

import time
from pathlib import Path

from PySide6.QtCore import Qt, QTimer
from PySide6.QtGui import QPixmap
from PySide6.QtWidgets import (QCheckBox, QComboBox, QDoubleSpinBox, QGridLayout, QGroupBox, QHBoxLayout, QLabel,
                               QPushButton, QSpinBox, QVBoxLayout)

from services.ui.fmt import compact_table
from services.ui.model import HEAD_PATHS


class ActionsBox:
    def _actions_box(self) -> QGroupBox:
        box = QGroupBox("Actions")
        v = QVBoxLayout(box)
        h = QHBoxLayout()
        self.path_combo = QComboBox()
        self.path_combo.setEditable(True)
        self.path_combo.addItems(HEAD_PATHS)
        self.path_combo.setToolTip("a built-in head path, or a JSON/CSV head path file")
        self.speed_spin = QDoubleSpinBox()
        self.speed_spin.setRange(0.05, 20.0)
        self.speed_spin.setValue(1.0)
        self.speed_spin.setSuffix("×")
        self.loop_check = QCheckBox("loop")
        self.loop_check.setChecked(True)
        self.play_button = QPushButton("Play head path")
        self.play_button.clicked.connect(self.play_path)
        for w in (self.path_combo, self.speed_spin, self.loop_check, self.play_button):
            h.addWidget(w)
        v.addLayout(h)
        shots = QGridLayout()
        self.shot_buttons, self.thumbs = {}, {}
        for col, eye in enumerate(("left", "right")):
            b = QPushButton(f"Screenshot {eye} eye")
            b.clicked.connect(lambda _=False, e=eye: self.take_screenshot(e))
            thumb = QLabel("no screenshot yet")
            thumb.setAlignment(Qt.AlignCenter)
            thumb.setFixedSize(190, 128)
            thumb.setStyleSheet("border: 1px solid palette(mid);")
            shots.addWidget(b, 0, col)
            shots.addWidget(thumb, 1, col)
            self.shot_buttons[eye], self.thumbs[eye] = b, thumb
        v.addLayout(shots)
        self.shot_label = QLabel(f"saved under {self.shots_dir}")
        self.shot_label.setWordWrap(True)
        v.addWidget(self.shot_label)
        m = QHBoxLayout()
        self.measure_frames = QSpinBox()
        self.measure_frames.setRange(2, 20000)
        self.measure_frames.setValue(300)
        self.measure_frames.setSuffix(" frames")
        self.measure_button = QPushButton("Measure")
        self.measure_button.setToolTip("frame-time percentiles over the next N frames (the stats request)")
        self.measure_button.clicked.connect(self.measure)
        m.addWidget(self.measure_frames)
        m.addWidget(self.measure_button, 1)
        v.addLayout(m)
        self.measure_label = QLabel("")
        self.measure_label.setStyleSheet("font-family: monospace;")
        self.measure_label.setTextInteractionFlags(Qt.TextSelectableByMouse)
        v.addWidget(self.measure_label)
        self.shutdown_button = QPushButton("Shut down pcvr…")
        self.shutdown_button.setToolTip("stop every service of this run (click twice)")
        self.shutdown_button.clicked.connect(self.request_shutdown)
        v.addWidget(self.shutdown_button)
        return box

    # ---- actions ----------------------------------------------------------------------------------
    def measure(self) -> None:
        frames = self.measure_frames.value()
        self.measure_button.setEnabled(False)
        self.measure_label.setText(f"measuring {frames} frames…")

        def done(summary):
            self.measure_button.setEnabled(True)
            self.measure_result = summary
            fps = f"{summary['fps']:.1f} fps" if summary.get("fps") else "fps unknown"
            head = f"{summary.get('frames', 0)} frames, {fps}, {summary.get('missed_vsyncs', 0)} missed vsyncs"
            self.measure_label.setText(head + "\n" + compact_table(summary))

        def failed(why):
            self.measure_button.setEnabled(True)
            self.measure_label.setText("")
            self.show_error(why)
        self.measure_runner.submit(self.model.measure, frames, on_ok=done, on_err=failed, tag="measure")

    def play_path(self) -> None:
        path = self.path_combo.currentText().strip() or "orbit"
        self.runner.submit(self.model.play_path, path, self.speed_spin.value(), self.loop_check.isChecked(),
                           on_ok=lambda _b: self.show_info(f"playing head path {path!r}"), on_err=self.show_error,
                           tag="play")

    def take_screenshot(self, eye: str, save: bool = True) -> None:
        self.runner.submit(self.model.screenshot, eye, self.shots_dir if save else None,
                           on_ok=lambda r, e=eye: self.show_screenshot(e, *r), on_err=self.show_error, tag="shot")

    def show_screenshot(self, eye: str, png: bytes, path: Path | None) -> None:
        pix = QPixmap()
        pix.loadFromData(png, "PNG")
        thumb = self.thumbs[eye]
        thumb.setPixmap(pix.scaled(thumb.size(), Qt.KeepAspectRatio, Qt.SmoothTransformation))
        thumb.setToolTip(str(path) if path else f"{eye} eye, {pix.width()}x{pix.height()}")
        if path:
            self.shot_label.setText(f"{eye} eye ({pix.width()}x{pix.height()}) saved to {path}")
            self.show_info(f"saved {path}")

    def request_shutdown(self) -> None:
        now = time.monotonic()
        if now - self._shutdown_armed > 3.0:
            self._shutdown_armed = now
            self.shutdown_button.setText("Click again to stop every service")
            QTimer.singleShot(3000, lambda: self.shutdown_button.setText("Shut down pcvr…"))
            return
        self._shutdown_armed = 0.0
        self.runner.submit(self.model.shutdown, on_ok=lambda _b: self.show_info("pcvr is shutting down"),
                           on_err=self.show_error, tag="shutdown")
