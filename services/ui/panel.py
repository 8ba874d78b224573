"""The desktop control panel: a Qt view over :class:`services.ui.model.PanelModel`.

Left: the connection (run id, HMD, uptime, every service's state, pid and restarts), live frame
stats with a frame-time sparkline, head-path playback, per-eye screenshots with thumbnails, and
shutdown. Right: the config form generated from ``protocol.config.KEYS``. A QTimer polls
``status`` every ``interval_ms`` through the worker thread (never blocking the GUI, and never
queueing a second poll behind a slow one); config changes are sent as soon as they are made and
a refused value puts the server's sentence in the status bar and shows the run's value again.
The actions box (head paths, screenshots, measuring, shutdown) is the mix-in
:class:`services.ui.actions.ActionsBox`.
"""
from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import Qt, QTimer
from PySide6.QtGui import QKeySequence, QShortcut
from PySide6.QtWidgets import (QGridLayout, QGroupBox, QHBoxLayout, QHeaderView, QLabel, QMainWindow, QPushButton,
                               QScrollArea, QTableWidget, QTableWidgetItem, QVBoxLayout, QWidget)

from services.ui.actions import ActionsBox
from services.ui.fmt import STAT_ROWS, fmt_uptime, fmt_value
from services.ui.form import ConfigForm
from services.ui.model import PanelModel, Snapshot
from services.ui.sparkline import Sparkline
from services.ui.worker import Runner


class ControlPanel(QMainWindow, ActionsBox):
    def __init__(self, model: PanelModel, shots_dir: str | Path | None = None, interval_ms: int = 500):
        super().__init__()
        self.model = model
        self.shots_dir = Path(shots_dir) if shots_dir else Path.cwd() / "pcvr-screenshots"
        self.runner = Runner(self)
        self.measure_runner = Runner(self)          # long stats requests, beside the polling
        self.measure_result: dict | None = None
        self.snapshot: Snapshot | None = None
        self.connected = False
        self.errors: list[str] = []               # every sentence shown in the status bar, for tests
        self._shutdown_armed = 0.0
        self.setWindowTitle(f"pcvr control panel — {model.run_id}")
        central = QWidget()
        row = QHBoxLayout(central)
        left = QVBoxLayout()
        left.addWidget(self._connection_box())
        left.addWidget(self._stats_box())
        left.addWidget(self._actions_box())
        left.addStretch(1)
        holder = QWidget()
        holder.setLayout(left)
        holder.setFixedWidth(430)
        side = QScrollArea()                         # never squeezed: scrolls on a small screen
        side.setWidget(holder)
        side.setWidgetResizable(True)
        side.setHorizontalScrollBarPolicy(Qt.ScrollBarAlwaysOff)
        side.setFrameShape(QScrollArea.NoFrame)
        side.setFixedWidth(430 + side.verticalScrollBar().sizeHint().width())
        row.addWidget(side)
        self.form = ConfigForm()
        self.form.changed.connect(self.send_config)
        scroll = QScrollArea()
        scroll.setWidget(self.form)
        scroll.setWidgetResizable(True)
        right = QVBoxLayout()
        bar = QHBoxLayout()
        bar.addWidget(QLabel("<b>Runtime config</b> (hover a setting for its help; changes apply at once)"), 1)
        self.defaults_button = QPushButton("Reset all to defaults")
        self.defaults_button.clicked.connect(self.reset_defaults)
        bar.addWidget(self.defaults_button)
        right.addLayout(bar)
        right.addWidget(scroll, 1)
        row.addLayout(right, 1)
        self.setCentralWidget(central)
        self.statusBar().showMessage("connecting…")
        self.timer = QTimer(self)
        self.timer.setInterval(interval_ms)
        self.timer.timeout.connect(self.poll)
        QShortcut(QKeySequence.Quit, self, self.close)
        QShortcut(QKeySequence.Refresh, self, self.reconnect)
        self.resize(1340, 920)

    # ---- building -----------------------------------------------------------------------------
    def _connection_box(self) -> QGroupBox:
        box = QGroupBox("Connection")
        v = QVBoxLayout(box)
        self.conn_label = QLabel("connecting…")
        self.conn_label.setTextInteractionFlags(Qt.TextSelectableByMouse)
        self.conn_label.setWordWrap(True)
        v.addWidget(self.conn_label)
        self.services_table = QTableWidget(0, 5)
        self.services_table.setHorizontalHeaderLabels(["service", "state", "pid", "restarts", "beat s"])
        self.services_table.verticalHeader().setVisible(False)
        self.services_table.setEditTriggers(QTableWidget.NoEditTriggers)
        hdr = self.services_table.horizontalHeader()
        hdr.setSectionResizeMode(QHeaderView.ResizeToContents)
        hdr.setSectionResizeMode(1, QHeaderView.Stretch)
        self.services_table.setWordWrap(False)
        self.services_table.setTextElideMode(Qt.ElideRight)
        self.services_table.verticalHeader().setDefaultSectionSize(22)
        self.services_table.setFixedHeight(22 * 4 + self.services_table.horizontalHeader().sizeHint().height() + 4)
        v.addWidget(self.services_table)
        self.reconnect_button = QPushButton("Reconnect")
        self.reconnect_button.setToolTip("attach again: the same endpoint, or the newest live run when this one is gone")
        self.reconnect_button.clicked.connect(self.reconnect)
        v.addWidget(self.reconnect_button)
        return box

    def _stats_box(self) -> QGroupBox:
        box = QGroupBox("Frame stats (last 90 frames)")
        v = QVBoxLayout(box)
        grid = QGridLayout()
        self.stat_labels: dict[str, QLabel] = {}
        for i, (title, attr) in enumerate(STAT_ROWS):
            value = QLabel("–")
            value.setAlignment(Qt.AlignRight | Qt.AlignVCenter)
            grid.addWidget(QLabel(title), i // 2, (i % 2) * 2)
            grid.addWidget(value, i // 2, (i % 2) * 2 + 1)
            self.stat_labels[attr] = value
        v.addLayout(grid)
        self.plot = Sparkline()
        v.addWidget(self.plot)
        return box

    # ---- polling --------------------------------------------------------------------------------
    def start(self) -> None:
        self.poll()
        self.timer.start()

    def poll(self) -> None:
        if not self.runner.busy("poll"):
            self.runner.submit(self.model.poll, on_ok=self.show_snapshot, on_err=self._lost, tag="poll")

    def show_snapshot(self, snap: Snapshot) -> None:
        first = self.snapshot is None or snap.config_seq != self.snapshot.config_seq
        self.snapshot, self.connected = snap, True
        st = snap.status
        self.conn_label.setText(
            f"<b>run {st.get('run_id', '?')}</b> · {st.get('hmd', '?')} HMD · up {fmt_uptime(st.get('uptime_s', 0))} · "
            f"{st.get('frames', 0):,} frames<br>datasets: {', '.join(Path(d).name for d in st.get('datasets', []))}")
        t = self.services_table
        t.setRowCount(len(snap.services))
        for r, s in enumerate(snap.services):
            beat = s["heartbeat_age_s"]
            cells = (s["name"], ("" if s["alive"] else "DOWN: ") + s["state"], str(s["pid"] or "–"),
                     str(s["restarts"]), "–" if beat is None else f"{beat:.1f}")
            for c, text in enumerate(cells):
                item = QTableWidgetItem(text)
                item.setToolTip(text)
                if not s["alive"]:
                    item.setForeground(Qt.red)
                t.setItem(r, c, item)
        latest = snap.samples[-1] if snap.samples else None
        for attr, label in self.stat_labels.items():
            label.setText(fmt_value(getattr(latest, attr, None)))
        tail = snap.samples[-120:]
        fps = float(snap.values.get("target_fps") or 90.0)
        self.plot.set_data({"cpu ms": [s.cpu_ms for s in tail], "gpu ms": [s.gpu_ms for s in tail],
                            "wall ms": [s.wall_ms for s in tail]}, target=1000.0 / fps)
        if first:
            self.form.set_values(snap.values)
        shown = self.statusBar().currentMessage()
        if shown in ("connecting…", "") or shown.startswith("disconnected"):
            self.show_info(f"connected to {self.model.client.endpoint}")

    def _lost(self, why: str) -> None:
        self.connected = False
        self.conn_label.setText(f"<b>disconnected</b>: {why}")
        self.show_error(f"disconnected: {why}")

    def show_error(self, sentence: str) -> None:
        self.errors.append(sentence)
        self.statusBar().setStyleSheet("color: #b00020;")
        self.statusBar().showMessage(sentence)

    def show_info(self, text: str) -> None:
        self.statusBar().setStyleSheet("")
        self.statusBar().showMessage(text, 8000)

    # ---- actions ----------------------------------------------------------------------------------
    def send_config(self, name: str, value) -> None:
        def ok(v, n=name):
            self.show_info(f"{n} = {v}")
        def refused(why):
            self.show_error(why)
            self.runner.submit(self.model.refresh_config, on_ok=self.form.set_values, on_err=self.show_error)
        self.runner.submit(self.model.set_value, name, value, on_ok=ok, on_err=refused, tag="config")

    def reset_defaults(self) -> None:
        self.runner.submit(self.model.reset_defaults, on_ok=lambda values: (self.form.set_values(values),
                           self.show_info("every setting is back to its default")), on_err=self.show_error, tag="config")

    def reconnect(self) -> None:
        def ok(_st):
            self.snapshot = None
            self.setWindowTitle(f"pcvr control panel — {self.model.run_id}")
            self.show_info(f"attached to run {self.model.run_id}")
            self.poll()
        self.runner.submit(self.model.reattach, on_ok=ok, on_err=self._lost, tag="reconnect")

    def closeEvent(self, event) -> None:
        self.timer.stop()
        self.runner.close(wait=True)
        self.measure_runner.close(wait=True)
        super().closeEvent(event)
