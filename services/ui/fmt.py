"""Text for the panel: stat rows, numbers, uptimes, a measurement and its percentile table (plain Python, no Qt)."""

from __future__ import annotations

from protocol import api as A

STAT_ROWS = (
    ("fps", "fps"),
    ("cpu ms", "cpu_ms"),
    ("cpu p99 ms", "cpu_p99_ms"),
    ("gpu ms", "gpu_ms"),
    ("wall ms", "wall_ms"),
    ("points drawn", "points"),
    ("nodes", "nodes"),
    ("budget", "budget"),
    ("missed vsyncs", "missed"),
)


def compact_table(
    summary: A.StatsReply, keys=("cpu_ms", "gpu_ms", "wall_ms"), cols=("mean", "p50", "p99", "max")
) -> str:
    lines = [" " * 8 + "".join(f"{c:>8s}" for c in cols)]
    for k in keys:
        d = getattr(summary, k) or {}
        if d.get("n"):
            lines.append(f"{k.replace('_ms', ' ms'):8s}" + "".join(f"{d[c]:8.2f}" for c in cols))
    return "\n".join(lines)


def measurement_text(summary: A.StatsReply) -> str:
    """A stats reply as the measure box shows it: frames, fps and missed vsyncs above the table."""
    fps = f"{summary.fps:.1f} fps" if summary.fps else "fps unknown"
    head = f"{summary.frames} frames, {fps}, {summary.missed_vsyncs} missed vsyncs"
    return head + "\n" + compact_table(summary)


def fmt_uptime(s: float) -> str:
    s = int(s)
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


def fmt_value(v) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:,.0f}" if abs(v) >= 1000 else f"{v:.2f}"
    return f"{v:,}"
