"""A progress bar for long builds: points/s and ETA on a terminal, silent otherwise."""

from __future__ import annotations

import sys
import time


class Progress:
    def __init__(self, enabled: bool | None = None, stream=None):
        self.stream = stream or sys.stderr
        self.enabled = self.stream.isatty() if enabled is None else enabled
        self._phase = ""
        self._total = 0
        self._done = 0
        self._t0 = time.perf_counter()
        self._last = 0.0

    def phase(self, name: str, total: int) -> None:
        self.finish()
        self._phase, self._total, self._done = name, max(int(total), 1), 0
        self._t0 = time.perf_counter()
        self._last = 0.0
        self._draw(force=True)

    def advance(self, n: int) -> None:
        self._done += int(n)
        self._draw()

    def _draw(self, force: bool = False) -> None:
        if not self.enabled or not self._phase:
            return
        now = time.perf_counter()
        if not force and now - self._last < 0.2 and self._done < self._total:
            return
        self._last = now
        dt = max(now - self._t0, 1e-9)
        frac = min(self._done / self._total, 1.0)
        rate = self._done / dt
        eta = (self._total - self._done) / rate if rate > 0 else float("inf")
        width = 28
        bar = "#" * int(frac * width) + "-" * (width - int(frac * width))
        eta_s = f"{eta:5.1f}s" if eta != float("inf") else "  ?  "
        self.stream.write(f"\r{self._phase:<12} [{bar}] {frac * 100:5.1f}%  {rate / 1e6:6.2f} M pts/s  ETA {eta_s}")
        self.stream.flush()

    def finish(self) -> None:
        if self.enabled and self._phase:
            self._done = self._total
            self._draw(force=True)
            self.stream.write("\n")
            self.stream.flush()
        self._phase = ""
