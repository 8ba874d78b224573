"""Frame-stats summaries: what ``pcvr api stats --frames N`` and the benchmarks print.

Percentiles matter more than means for VR: one 30 ms frame among 89 fast ones is a visible judder,
so every duration is summarised as mean, p50, p95, p99 and max.
"""

from __future__ import annotations

import numpy as np

DURATIONS = ("cpu_ms", "gpu_ms", "wall_ms", "drain_ms", "upload_ms", "draw_ms", "submit_ms")


def describe(values) -> dict:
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


def summarize(frames: list, seconds: float | None = None) -> dict:
    """``frames``: :class:`~protocol.messages.FrameStats`, oldest first; the fields of
    :class:`~protocol.api.StatsReply`."""
    if not frames:
        return {"frames": 0}
    out = {"frames": len(frames), "first_frame": frames[0].frame, "last_frame": frames[-1].frame}
    span = frames[-1].frame - frames[0].frame + 1
    if seconds:
        out["seconds"] = seconds
        out["fps"] = len(frames) / seconds
    out["missed_vsyncs"] = int(sum(f.missed for f in frames))
    out["dropped_stats"] = int(span - len(frames))
    for k in DURATIONS + ("pose_to_draw_ms",):
        out[k] = describe(getattr(f, k) for f in frames)
    for k in ("points", "nodes", "resident_nodes", "resident_points"):
        values = [getattr(f, k) for f in frames]
        out[k] = {"mean": float(np.mean(values)), "max": int(max(values))}
    budgets = [int(f.budget) for f in frames if f.budget >= 0]
    out["budget"] = (
        {"mean": float(np.mean(budgets)), "min": int(min(budgets)), "max": int(max(budgets)), "last": budgets[-1]}
        if budgets
        else {"n": 0}
    )
    out["uploads"] = int(sum(f.uploads for f in frames))
    out["upload_points"] = int(sum(f.upload_points for f in frames))
    return out


def table(summary: dict, keys=DURATIONS + ("pose_to_draw_ms",)) -> str:
    lines = [f"{'':18s} {'mean':>8s} {'p50':>8s} {'p95':>8s} {'p99':>8s} {'max':>8s}"]
    for k in keys:
        d = summary.get(k, {})
        if d.get("n"):
            lines.append(f"{k:18s} " + " ".join(f"{d[s]:8.2f}" for s in ("mean", "p50", "p95", "p99", "max")))
    return "\n".join(lines)
