"""The garbage collector kept out of a frame loop: what exists at start frozen, every pause measured.

CPython's full (generation 2) collection walks every tracked object the process holds. Render
holds about 36,000 once its imports (numpy, pyarrow, zmq, moderngl) and its GL pipeline are up,
and a full collection of them took 25 ms at start-up and 49-76 ms in the loop on the two-core
machine: one such pause every minute or two, in the middle of whatever frame allocated the object
that tipped the threshold, is a stall of 2-3 frames at llvmpipe's 23 ms and 5-7 frames at 90 Hz,
the longest gap render had with no fault anywhere. Those objects live as long as the process, so
:func:`gc.freeze` moves them out of the collector's reach once, after one collection; what the
loop allocates afterwards is collected as before, and a full collection then took 1 ms. The
price: a frozen object that later ends up in a reference cycle of garbage is never freed (plain
reference counting still frees everything else), which bounds what can leak to what start-up
built once, e.g. the first pipeline if a config change replaces it.

The pauses are measured through :data:`gc.callbacks` (one call at each collection's start and
end) and go into the service's heartbeat counters, so ``pcvr api status`` says whether the
collector still costs frames.
"""

from __future__ import annotations

import gc
import time


class GcPauses:
    """``freeze()`` once the service is set up; ``counters()`` for its heartbeat."""

    def __init__(self) -> None:
        self.frozen = 0  # objects frozen at start (gc.get_freeze_count walks them: counted once)
        self.collections = 0
        self.full_collections = 0
        self.longest_ms = 0.0
        self.total_ms = 0.0
        self._started: float | None = None
        gc.callbacks.append(self._on_collect)

    def freeze(self) -> int:
        """Collect what is garbage now, then move every surviving object to the permanent
        generation; returns how many were frozen. The pauses are counted from here on."""
        gc.collect()
        gc.freeze()
        self.collections = self.full_collections = 0
        self.longest_ms = self.total_ms = 0.0
        self.frozen = gc.get_freeze_count()
        return self.frozen

    def _on_collect(self, phase: str, info: dict) -> None:
        if phase == "start":
            self._started = time.perf_counter()
            return
        if self._started is None:
            return
        ms = (time.perf_counter() - self._started) * 1e3
        self._started = None
        self.collections += 1
        self.full_collections += info.get("generation") == 2
        self.total_ms += ms
        self.longest_ms = max(self.longest_ms, ms)

    def counters(self) -> dict:
        return {
            "gc_frozen_objects": self.frozen,
            "gc_collections": self.collections,
            "gc_full_collections": self.full_collections,
            "gc_longest_ms": round(self.longest_ms, 2),
            "gc_total_ms": round(self.total_ms, 2),
        }

    def close(self) -> None:
        if self._on_collect in gc.callbacks:
            gc.callbacks.remove(self._on_collect)
