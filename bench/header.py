"""The first line a benchmark prints: what it runs, on how loaded a machine. Every figure on a
shared machine is read against the load average, so it is on the header of every run."""

from __future__ import annotations

import os


def load_average() -> float:
    """The 1-minute load average (NaN where the platform has none)."""
    return os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")


def bench_header(title: str, details: str) -> str:
    """Print ``TITLE: DETAILS; load L, N cpus`` (flushed: a long run shows it at once) and return it."""
    line = f"{title}: {details}; load {load_average():.2f}, {os.cpu_count()} cpus"
    print(line, flush=True)
    return line
