"""The frame stats box: the newest frame sample's numbers and a frame-time plot of the recent ones."""

from __future__ import annotations

from PySide6.QtCore import Qt
from PySide6.QtWidgets import QGridLayout, QGroupBox, QLabel, QVBoxLayout, QWidget

from services.ui.fmt import STAT_ROWS, fmt_value
from services.ui.model import FrameSample
from services.ui.sparkline import Sparkline

PLOTTED = 120  # samples in the plot (one per poll)


class StatsBox(QGroupBox):
    """Two columns of ``STAT_ROWS`` (``labels[attr]`` holds each value) above a :class:`Sparkline`
    of cpu/gpu/wall ms with the frame budget of the target rate as its target line."""

    def __init__(self, parent: QWidget | None = None):
        super().__init__("Frame stats (last 90 frames)", parent)
        v = QVBoxLayout(self)
        grid = QGridLayout()
        self.labels: dict[str, QLabel] = {}
        for i, (title, attr) in enumerate(STAT_ROWS):
            value = QLabel("–")
            value.setAlignment(Qt.AlignRight | Qt.AlignVCenter)
            grid.addWidget(QLabel(title), i // 2, (i % 2) * 2)
            grid.addWidget(value, i // 2, (i % 2) * 2 + 1)
            self.labels[attr] = value
        v.addLayout(grid)
        self.plot = Sparkline()
        v.addWidget(self.plot)

    def show_samples(self, samples: list[FrameSample], target_fps: float) -> None:
        latest = samples[-1] if samples else None
        for attr, label in self.labels.items():
            label.setText(fmt_value(getattr(latest, attr, None)))
        tail = samples[-PLOTTED:]
        self.plot.set_data(
            {
                "cpu ms": [s.cpu_ms for s in tail],
                "gpu ms": [s.gpu_ms for s in tail],
                "wall ms": [s.wall_ms for s in tail],
            },
            target=1000.0 / target_fps,
        )
