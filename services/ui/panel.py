"""The desktop control panel: a Qt view over :class:`services.ui.model.PanelModel`.

Left: the connection box (run id, HMD, uptime, every service's state, pid and restarts), the
frame stats box with a frame-time sparkline, and the actions (head-path playback, per-eye
screenshots with thumbnails, the timed measurement, shutdown). Right: the config pane generated
from ``protocol.config.KEYS``. Each box is a widget that shows what it is given and emits a
signal for what the user asked; :class:`ControlPanel` turns those signals into model calls on a
worker thread and hands the answers back. A QTimer polls ``status`` every ``interval_ms`` (never
blocking the GUI, and never queueing a second poll behind a slow one); config changes are sent as
soon as they are made and a refused value puts the server's sentence in the status bar and shows
the run's value again.
"""

from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import Qt, QTimer
from PySide6.QtGui import QKeySequence, QShortcut
from PySide6.QtWidgets import QGroupBox, QHBoxLayout, QMainWindow, QScrollArea, QVBoxLayout, QWidget

from services.ui.actions import HeadPathBox, MeasureBox, ScreenshotBox, ShutdownButton
from services.ui.connection import ConnectionBox
from services.ui.form import ConfigPane
from services.ui.model import PanelModel, Snapshot
from services.ui.stats import StatsBox
from services.ui.worker import Runner

SIDE_PX = 430  # the left column's width


class ControlPanel(QMainWindow):
    def __init__(self, model: PanelModel, shots_dir: str | Path | None = None, interval_ms: int = 500):
        super().__init__()
        self.model = model
        self.shots_dir = Path(shots_dir) if shots_dir else Path.cwd() / "pcvr-screenshots"
        self.runner = Runner(self)
        self.measure_runner = Runner(self)  # long stats requests, beside the polling
        self.snapshot: Snapshot | None = None
        self.connected = False
        self.errors: list[str] = []  # every sentence shown in the status bar, for tests
        self.connection = ConnectionBox()
        self.stats = StatsBox()
        self.head_path = HeadPathBox()
        self.screenshots = ScreenshotBox(self.shots_dir)
        self.measurement = MeasureBox()
        self.shutdown_button = ShutdownButton()
        self.config = ConfigPane()
        self.connection.reconnect_requested.connect(self.reconnect)
        self.head_path.play_requested.connect(self.play_path)
        self.screenshots.screenshot_requested.connect(self.take_screenshot)
        self.measurement.measure_requested.connect(self.measure)
        self.shutdown_button.shutdown_requested.connect(self.shutdown)
        self.config.changed.connect(self.send_config)
        self.config.reset_requested.connect(self.reset_defaults)
        self.setWindowTitle(f"pcvr control panel — {model.run_id}")
        self.setCentralWidget(self._layout())
        self.statusBar().showMessage("connecting…")
        self.timer = QTimer(self)
        self.timer.setInterval(interval_ms)
        self.timer.timeout.connect(self.poll)
        QShortcut(QKeySequence.Quit, self, self.close)
        QShortcut(QKeySequence.Refresh, self, self.reconnect)
        self.resize(1340, 920)

    def _layout(self) -> QWidget:
        actions = QGroupBox("Actions")
        v = QVBoxLayout(actions)
        for w in (self.head_path, self.screenshots, self.measurement, self.shutdown_button):
            v.addWidget(w)
        left = QVBoxLayout()
        for box in (self.connection, self.stats, actions):
            left.addWidget(box)
        left.addStretch(1)
        holder = QWidget()
        holder.setLayout(left)
        holder.setFixedWidth(SIDE_PX)
        side = QScrollArea()  # never squeezed: scrolls on a small screen
        side.setWidget(holder)
        side.setWidgetResizable(True)
        side.setHorizontalScrollBarPolicy(Qt.ScrollBarAlwaysOff)
        side.setFrameShape(QScrollArea.NoFrame)
        side.setFixedWidth(SIDE_PX + side.verticalScrollBar().sizeHint().width())
        central = QWidget()
        row = QHBoxLayout(central)
        row.addWidget(side)
        row.addWidget(self.config, 1)
        return central

    # ---- polling --------------------------------------------------------------------------------
    def start(self) -> None:
        self.poll()
        self.timer.start()

    def stop(self) -> None:
        """Stop polling and finish the requests in flight (before the model is closed)."""
        self.timer.stop()
        self.runner.close(wait=True)
        self.measure_runner.close(wait=True)

    def poll(self) -> None:
        if not self.runner.busy("poll"):
            self.runner.submit(self.model.poll, on_ok=self.show_snapshot, on_err=self._lost, tag="poll")

    def show_snapshot(self, snap: Snapshot) -> None:
        first = self.snapshot is None or snap.config_seq != self.snapshot.config_seq
        self.snapshot, self.connected = snap, True
        self.connection.show_run(snap.run)
        self.connection.show_services(snap.services)
        self.stats.show_samples(snap.samples, snap.target_fps)
        if first:
            self.config.set_values(snap.values)
        shown = self.statusBar().currentMessage()
        if shown in ("connecting…", "") or shown.startswith("disconnected"):
            self.show_info(f"connected to {self.model.endpoint}")

    def _lost(self, why: str) -> None:
        self.connected = False
        self.connection.show_lost(why)
        self.show_error(f"disconnected: {why}")

    def show_error(self, sentence: str) -> None:
        self.errors.append(sentence)
        self.statusBar().setStyleSheet("color: #b00020;")
        self.statusBar().showMessage(sentence)

    def show_info(self, text: str) -> None:
        self.statusBar().setStyleSheet("")
        self.statusBar().showMessage(text, 8000)

    # ---- requests from the boxes ------------------------------------------------------------------
    def send_config(self, name: str, value) -> None:
        def ok(v, n=name):
            self.show_info(f"{n} = {v}")

        def refused(why):
            self.show_error(why)
            self.runner.submit(self.model.refresh_config, on_ok=self.config.set_values, on_err=self.show_error)

        self.runner.submit(self.model.set_value, name, value, on_ok=ok, on_err=refused, tag="config")

    def reset_defaults(self) -> None:
        def ok(values):
            self.config.set_values(values)
            self.show_info("every setting is back to its default")

        self.runner.submit(self.model.reset_defaults, on_ok=ok, on_err=self.show_error, tag="config")

    def reconnect(self) -> None:
        def ok(_status):
            self.snapshot = None
            self.setWindowTitle(f"pcvr control panel — {self.model.run_id}")
            self.show_info(f"attached to run {self.model.run_id}")
            self.poll()

        self.runner.submit(self.model.reattach, on_ok=ok, on_err=self._lost, tag="reconnect")

    def play_path(self, path: str, speed: float = 1.0, loop: bool = True) -> None:
        self.runner.submit(
            self.model.play_path,
            path,
            speed,
            loop,
            on_ok=lambda _body: self.show_info(f"playing head path {path!r}"),
            on_err=self.show_error,
            tag="play",
        )

    def take_screenshot(self, eye: str, save: bool = True) -> None:
        """One eye's image as its thumbnail; saved under ``shots_dir`` unless ``save`` is false."""

        def ok(shot):
            png, path = shot
            self.screenshots.show_screenshot(eye, png, path)
            if path:
                self.show_info(f"saved {path}")

        self.runner.submit(
            self.model.screenshot, eye, self.shots_dir if save else None, on_ok=ok, on_err=self.show_error, tag="shot"
        )

    def measure(self, frames: int) -> None:
        """Frame stats over the next ``frames`` frames, on a runner of its own so polling goes on."""

        def failed(why):
            self.measurement.show_failed()
            self.show_error(why)

        self.measure_runner.submit(
            self.model.measure, frames, on_ok=self.measurement.show_result, on_err=failed, tag="measure"
        )

    def shutdown(self) -> None:
        self.runner.submit(
            self.model.shutdown,
            on_ok=lambda _body: self.show_info("pcvr is shutting down"),
            on_err=self.show_error,
            tag="shutdown",
        )

    def closeEvent(self, event) -> None:
        self.stop()
        super().closeEvent(event)
