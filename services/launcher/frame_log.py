"""The frame stats render published, as the launcher keeps them for ``stats --past`` and ``status``.

Why numbers in a ring instead of the messages: ``stats --past`` may summarise the newest 20000
frames, so that many must be kept; as decoded :class:`~protocol.messages.FrameStats` objects (a
dataclass, its floats, its ``load_ms`` list) they take about 1.2 KB each, 24 MB once the log is
full, and the launcher's memory grew by that much over the first 10 minutes of every run (11
minutes of frames at llvmpipe's 30 fps). Kept as one row of float64 per frame, only the fields the
summaries read, the whole log is 2.9 MB, allocated once: its size does not depend on how long the
run has been going.
"""

from __future__ import annotations

import time

import numpy as np

from protocol import messages as M
from services.launcher.stats import COLUMNS

CAPACITY = 20000  # the most frames ``stats`` may ask for (protocol.api.StatsRequest)


class FrameLog:
    """The newest ``capacity`` frames (arrival time and :data:`~services.launcher.stats.COLUMNS`),
    the count of all seen and the newest pose."""

    def __init__(self, capacity: int = CAPACITY):
        self._rows = np.zeros((capacity, 1 + len(COLUMNS)), np.float64)
        self.seen = 0
        self.last_pose: M.Pose | None = None

    @property
    def capacity(self) -> int:
        return len(self._rows)

    @property
    def nbytes(self) -> int:
        return self._rows.nbytes

    def __len__(self) -> int:
        return min(self.seen, self.capacity)

    def add(self, stats: M.FrameStats) -> None:
        row = self._rows[self.seen % self.capacity]
        row[0] = time.monotonic()
        row[1:] = [getattr(stats, k) for k in COLUMNS]
        self.seen += 1

    def newest(self, n: int) -> dict[str, np.ndarray]:
        """The newest ``n`` frames (fewer if fewer were seen), oldest first: ``t`` (arrival,
        monotonic seconds) and one array per column."""
        n = max(0, min(int(n), len(self)))
        rows = self._rows[np.arange(self.seen - n, self.seen) % self.capacity]
        return {"t": rows[:, 0], **{k: rows[:, 1 + i] for i, k in enumerate(COLUMNS)}}
