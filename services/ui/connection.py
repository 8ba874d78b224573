"""The connection box: the run the panel is attached to, every service's state, and Reconnect."""

from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import (
    QGroupBox,
    QHeaderView,
    QLabel,
    QPushButton,
    QTableWidget,
    QTableWidgetItem,
    QVBoxLayout,
    QWidget,
)

from services.ui.fmt import fmt_uptime
from services.ui.model import RunHeader

ROW_PX = 22
VISIBLE_ROWS = 4


class ConnectionBox(QGroupBox):
    """Run id, HMD, uptime and datasets above a table of the services (a dead one in red); the
    Reconnect button emits :attr:`reconnect_requested`."""

    reconnect_requested = Signal()

    def __init__(self, parent: QWidget | None = None):
        super().__init__("Connection", parent)
        v = QVBoxLayout(self)
        self.label = QLabel("connecting…")
        self.label.setTextInteractionFlags(Qt.TextSelectableByMouse)
        self.label.setWordWrap(True)
        v.addWidget(self.label)
        t = self.services_table = QTableWidget(0, 6)
        t.setHorizontalHeaderLabels(["service", "state", "pid", "nice", "restarts", "beat s"])
        t.verticalHeader().setVisible(False)
        t.setEditTriggers(QTableWidget.NoEditTriggers)
        hdr = t.horizontalHeader()
        hdr.setSectionResizeMode(QHeaderView.ResizeToContents)
        hdr.setSectionResizeMode(1, QHeaderView.Stretch)
        t.setWordWrap(False)
        t.setTextElideMode(Qt.ElideRight)
        t.verticalHeader().setDefaultSectionSize(ROW_PX)
        t.setFixedHeight(ROW_PX * VISIBLE_ROWS + hdr.sizeHint().height() + 4)
        v.addWidget(t)
        b = self.reconnect_button = QPushButton("Reconnect")
        b.setToolTip("attach again: the same endpoint, or the newest live run when this one is gone")
        b.clicked.connect(lambda: self.reconnect_requested.emit())
        v.addWidget(b)

    def show_run(self, run: RunHeader) -> None:
        self.label.setText(
            f"<b>run {run.run_id}</b> · {run.hmd} HMD · up {fmt_uptime(run.uptime_s)} · {run.frames:,} frames<br>"
            f"datasets: {', '.join(Path(d).name for d in run.datasets)}"
        )

    def show_services(self, rows: list[dict]) -> None:
        """``rows`` as :meth:`services.ui.model.PanelModel.services` makes them."""
        t = self.services_table
        t.setRowCount(len(rows))
        for r, s in enumerate(rows):
            beat = s["heartbeat_age_s"]
            cells = (
                s["name"],
                ("" if s["alive"] else "DOWN: ") + s["state"],
                str(s["pid"] or "–"),
                "–" if s["niceness"] is None else f"{s['niceness']:+d}",
                str(s["restarts"]),
                "–" if beat is None else f"{beat:.1f}",
            )
            for c, text in enumerate(cells):
                item = QTableWidgetItem(text)
                item.setToolTip(text)
                if not s["alive"]:
                    item.setForeground(Qt.red)
                t.setItem(r, c, item)

    def show_lost(self, why: str) -> None:
        self.label.setText(f"<b>disconnected</b>: {why}")
