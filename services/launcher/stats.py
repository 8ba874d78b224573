"""Frame-stats summaries: what ``pcvr api stats --frames N`` and the benchmarks print.

Percentiles matter more than means for VR: one 30 ms frame among 89 fast ones is a visible judder,
so every duration is summarised as mean, p50, p95, p99 and max.
"""

from __future__ import annotations

import numpy as np

DURATIONS = ("cpu_ms", "gpu_ms", "wall_ms", "drain_ms", "upload_ms", "draw_ms", "submit_ms")
COUNTS = ("points", "nodes", "resident_nodes", "resident_points")
#: the fields of frame_stats a summary reads (:class:`~services.launcher.frame_log.FrameLog` keeps these)
COLUMNS = ("frame", "missed", *DURATIONS, "pose_to_draw_ms", *COUNTS, "budget", "uploads", "upload_points")


def describe(values) -> dict:
    """Of the values >= 0 (None, -1 and NaN: not measured)."""
    if isinstance(values, np.ndarray):
        a = values[values >= 0].astype(np.float64)
    else:
        a = np.asarray([v for v in values if v is not None and v >= 0], np.float64)
    if not len(a):
        return {"n": 0}
    return {
        "n": len(a),
        "mean": float(a.mean()),
        "p50": float(np.percentile(a, 50)),
        "p95": float(np.percentile(a, 95)),
        "p99": float(np.percentile(a, 99)),
        "max": float(a.max()),
    }


def summarize(frames: dict, seconds: float | None = None) -> dict:
    """``frames``: one array per :data:`COLUMNS` name, oldest frame first (what
    :meth:`~services.launcher.frame_log.FrameLog.newest` gives); the fields of
    :class:`~protocol.api.StatsReply`."""
    n = len(frames["frame"])
    if not n:
        return {"frames": 0}
    first, last = int(frames["frame"][0]), int(frames["frame"][-1])
    out = {"frames": n, "first_frame": first, "last_frame": last}
    if seconds:
        out["seconds"] = seconds
        out["fps"] = n / seconds
    out["missed_vsyncs"] = int(np.sum(frames["missed"]))
    out["dropped_stats"] = int(last - first + 1 - n)
    for k in DURATIONS + ("pose_to_draw_ms",):
        out[k] = describe(frames[k])
    for k in COUNTS:
        out[k] = {"mean": float(np.mean(frames[k])), "max": int(np.max(frames[k]))}
    budgets = frames["budget"][frames["budget"] >= 0].astype(np.int64)
    out["budget"] = (
        {
            "mean": float(np.mean(budgets)),
            "min": int(budgets.min()),
            "max": int(budgets.max()),
            "last": int(budgets[-1]),
        }
        if len(budgets)
        else {"n": 0}
    )
    out["uploads"] = int(np.sum(frames["uploads"]))
    out["upload_points"] = int(np.sum(frames["upload_points"]))
    return out


def table(summary: dict, keys=DURATIONS + ("pose_to_draw_ms",)) -> str:
    lines = [f"{'':18s} {'mean':>8s} {'p50':>8s} {'p95':>8s} {'p99':>8s} {'max':>8s}"]
    for k in keys:
        d = summary.get(k, {})
        if d.get("n"):
            lines.append(f"{k:18s} " + " ".join(f"{d[s]:8.2f}" for s in ("mean", "p50", "p95", "p99", "max")))
    return "\n".join(lines)
