"""The launcher's frame log: the newest 20000 frames in memory that does not grow with the run."""

from __future__ import annotations

import tracemalloc

import numpy as np

from protocol import messages as M
from services.launcher.frame_log import CAPACITY, FrameLog
from services.launcher.stats import summarize


def _stats(frame: int) -> M.FrameStats:
    """A distinct message per frame, as the launcher decodes one per frame_stats it receives."""
    return M.FrameStats(frame, 1.0 + frame % 7, 2.0, 30.0 + frame % 5, 0.1, 0.2, 20.0, 1.0, 5000 + frame, 3, 0,
                        budget=5319, load_ms=[12.5, 30.25], pipeline="pipeline")  # fmt: skip


def test_the_log_keeps_the_newest_frames_in_a_fixed_size_whatever_the_number_fed():
    log = FrameLog()
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        for f in range(CAPACITY + 1000):  # past its capacity: the first 1000 are dropped
            log.add(_stats(f))
        grown = tracemalloc.get_traced_memory()[0] - before
    finally:
        tracemalloc.stop()
    # the messages kept as they came would be ~1.2 KB a frame: ~30 MB here
    assert grown < 1_000_000, f"the frame log grew by {grown / 2**20:.1f} MiB over {log.seen} frames"
    assert log.seen == CAPACITY + 1000 and len(log) == CAPACITY and log.nbytes < 4 * 2**20
    newest = log.newest(CAPACITY)
    assert newest["frame"][0] == 1000 and newest["frame"][-1] == CAPACITY + 999
    assert np.all(np.diff(newest["frame"]) == 1) and np.all(np.diff(newest["t"]) >= 0)


def test_a_summary_of_the_newest_frames_reads_what_was_fed():
    log = FrameLog(capacity=10)
    assert summarize(log.newest(5)) == {"frames": 0}
    for f in range(12):
        log.add(_stats(f))
    s = summarize(log.newest(3))  # frames 9, 10, 11
    assert (s["frames"], s["first_frame"], s["last_frame"], s["dropped_stats"]) == (3, 9, 11, 0)
    assert s["cpu_ms"]["max"] == 1.0 + 11 % 7 and s["wall_ms"]["mean"] == 30.0 + (4 + 0 + 1) / 3
    assert s["points"] == {"mean": 5010.0, "max": 5011} and s["budget"]["last"] == 5319
    assert s["pose_to_draw_ms"] == {"n": 0}  # -1: not measured
    assert len(log.newest(100)["frame"]) == 10
