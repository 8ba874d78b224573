"""A small custom-painted frame-time plot: a few series and a target line, no plotting library."""

from __future__ import annotations

import math

from PySide6.QtCore import QPointF, QRectF, QSize, Qt
from PySide6.QtGui import QColor, QPainter, QPainterPath, QPen
from PySide6.QtWidgets import QSizePolicy, QWidget

COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd")


class Sparkline(QWidget):
    """``set_data({"cpu ms": [..], "gpu ms": [..]}, target=11.1)``; ``None`` entries leave gaps."""

    def __init__(self, parent: QWidget | None = None):
        super().__init__(parent)
        self.series: dict[str, list[float | None]] = {}
        self.target: float | None = None
        self.setMinimumSize(200, 80)
        self.setSizePolicy(QSizePolicy.Expanding, QSizePolicy.Fixed)

    def sizeHint(self) -> QSize:
        return QSize(360, 96)

    def set_data(self, series: dict[str, list[float | None]], target: float | None = None) -> None:
        self.series = {k: list(v) for k, v in series.items()}
        self.target = target
        self.update()

    def top(self) -> float:
        values = [v for s in self.series.values() for v in s if v is not None]
        hi = max(values + ([self.target * 1.25] if self.target else []), default=1.0)
        return max(hi * 1.1, 1e-3)

    def paintEvent(self, _event) -> None:
        p = QPainter(self)
        p.setRenderHint(QPainter.Antialiasing)
        pal = self.palette()
        p.fillRect(self.rect(), pal.base())
        fm = p.fontMetrics()
        left, legend_h = fm.horizontalAdvance("000.0") + 6, fm.height() + 2
        plot = QRectF(left, legend_h, self.width() - left - 4, self.height() - legend_h - 4)
        p.setPen(QPen(pal.mid().color()))
        p.drawRect(plot)
        top = self.top()
        p.setPen(pal.text().color())
        p.drawText(QRectF(0, plot.top() - fm.height() / 2, left - 3, fm.height()), Qt.AlignRight, f"{top:.1f}")
        p.drawText(QRectF(0, plot.bottom() - fm.height() / 2, left - 3, fm.height()), Qt.AlignRight, "0")
        y = lambda v: plot.bottom() - (v / top) * plot.height()
        if self.target:
            # on a pixel row's centre: a 1 px line between two rows would be two pale rows
            ty = math.floor(y(self.target)) + 0.5
            p.setPen(QPen(QColor("#d62728"), 1, Qt.DashLine))
            p.drawLine(QPointF(plot.left(), ty), QPointF(plot.right(), ty))
        x_legend = left
        for i, (name, values) in enumerate(self.series.items()):
            color = QColor(COLORS[i % len(COLORS)])
            n = max(len(values), 2)
            path, pen_down = QPainterPath(), False
            for j, v in enumerate(values):
                if v is None:
                    pen_down = False
                    continue
                pt = QPointF(plot.left() + plot.width() * j / (n - 1), y(min(v, top)))
                path.lineTo(pt) if pen_down else path.moveTo(pt)
                pen_down = True
            p.setPen(QPen(color, 1.6))
            p.drawPath(path)
            p.fillRect(QRectF(x_legend, 4, 10, fm.height() - 6), color)
            p.setPen(pal.text().color())
            p.drawText(QPointF(x_legend + 13, fm.ascent()), name)
            x_legend += 13 + fm.horizontalAdvance(name) + 12
        if self.target:
            p.setPen(QColor("#d62728"))
            p.drawText(QPointF(x_legend, fm.ascent()), f"- - target {self.target:.1f} ms")
        p.end()
