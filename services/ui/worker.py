"""Run socket API requests off the GUI thread and hand the results back to it.

One worker thread executes jobs in order (the model's one ZeroMQ socket is only ever used from
that thread); each result comes back through a queued Qt signal, so callbacks run on the GUI
thread. An exception becomes a one-line sentence for the status bar, never a traceback.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

from PySide6.QtCore import QObject, Signal

from services.launcher.client import ApiError


def sentence(exc: BaseException) -> str:
    if isinstance(exc, ApiError):
        return str(exc)
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


class Runner(QObject):
    """``submit(fn, *args, on_ok=..., on_err=...)``; ``busy(tag)`` tells whether a tagged job is queued."""

    _done = Signal(object)

    def __init__(self, parent: QObject | None = None):
        super().__init__(parent)
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="pcvr-ui")
        self._tags: dict[str, int] = {}
        self._closed = False
        self._done.connect(self._deliver)

    def busy(self, tag: str) -> bool:
        return self._tags.get(tag, 0) > 0

    @property
    def pending(self) -> int:
        return sum(self._tags.values())

    def submit(
        self,
        fn: Callable[..., Any],
        *args,
        on_ok: Callable[[Any], None] | None = None,
        on_err: Callable[[str], None] | None = None,
        tag: str = "job",
    ) -> None:
        if self._closed:
            return
        self._tags[tag] = self._tags.get(tag, 0) + 1

        def job():
            try:
                item = (True, fn(*args))
            except Exception as exc:
                item = (False, sentence(exc))
            if not self._closed:
                self._done.emit((tag, item, on_ok, on_err))

        self._pool.submit(job)

    def _deliver(self, payload) -> None:
        tag, (ok, value), on_ok, on_err = payload
        self._tags[tag] = max(0, self._tags.get(tag, 0) - 1)
        if ok and on_ok is not None:
            on_ok(value)
        elif not ok and on_err is not None:
            on_err(value)

    def close(self, wait: bool = True) -> None:
        self._closed = True
        self._pool.shutdown(wait=wait, cancel_futures=True)
