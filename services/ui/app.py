"""Start the control panel on a model: the window (``pcvr ui``) or one offscreen PNG of it."""

from __future__ import annotations

import contextlib
import signal
import sys
import time
from pathlib import Path

from PySide6.QtCore import QCoreApplication, QEventLoop, QTimer
from PySide6.QtWidgets import QApplication

from services.ui.model import PanelModel
from services.ui.panel import ControlPanel


def application() -> QApplication:
    app = QApplication.instance()
    if app is None:
        app = QApplication([sys.argv[0] if sys.argv else "pcvr-ui"])
        app.setApplicationName("pcvr control panel")
    return app


@contextlib.contextmanager
def quit_on_signals(app: QApplication):
    """Ctrl-C / SIGTERM close the window cleanly (Qt's loop would otherwise keep Python's handlers
    from running: a short timer hands control back to the interpreter)."""
    stopped = []

    def stop(signum, _frame):
        stopped.append(signum)
        app.quit()

    old = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    tick = QTimer()
    tick.timeout.connect(lambda: None)
    tick.start(200)
    try:
        yield stopped
    finally:
        tick.stop()
        for s, h in old.items():
            signal.signal(s, h)


def wait_for(pred, timeout: float) -> bool:
    """Process Qt events until ``pred()`` is true or ``timeout`` seconds pass."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        QCoreApplication.processEvents(QEventLoop.AllEvents, 50)
        if pred():
            return True
        time.sleep(0.01)
    return bool(pred())


def render_png(
    panel: ControlPanel, out: str | Path, polls: int = 6, measure_frames: int = 30, timeout: float = 20.0
) -> Path:
    """Fill the panel from a few real polls, both eyes' images and a short measurement, then grab it."""
    out = Path(out)
    for eye in ("left", "right"):
        panel.take_screenshot(eye, save=False)
    panel.measurement.frames.setValue(measure_frames)
    panel.measurement.request()
    for _ in range(polls):
        panel.poll()
        wait_for(lambda: not panel.runner.busy("poll"), timeout)
        wait_for(lambda: False, 0.25)
    wait_for(lambda: panel.runner.pending == 0 and panel.measure_runner.pending == 0, timeout)
    panel.show_info(f"connected to {panel.model.endpoint}")
    QCoreApplication.processEvents()
    out.parent.mkdir(parents=True, exist_ok=True)
    if not panel.grab().save(str(out), "PNG"):
        raise OSError(f"could not write {out}")
    return out


def main(model: PanelModel, screenshot: str | None = None, shots_dir: str | None = None) -> int:
    app = application()
    panel = ControlPanel(model, shots_dir=shots_dir)
    try:
        if screenshot:
            render_png(panel, screenshot)
            print(f"wrote {screenshot}")
            return 0
        panel.show()
        panel.start()
        with quit_on_signals(app):
            return int(app.exec())
    finally:
        panel.stop()
        panel.deleteLater()
