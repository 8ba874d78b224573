"""Where the machine's CPU went while a benchmark ran: to the run's processes, to this benchmark
process, to everything else on the machine, and to the hypervisor (steal).

Why: on the shared VM render's frames slow 2-5x in runs of seconds with no fault near them, and a
soak's figures mean something only beside what else took the cores then. Read from ``/proc``
every ``period`` seconds (a few hundred microseconds of this process's CPU each): ``/proc/stat``
for the machine, and for the run the launcher's own CPU, what its waited-for children used
(``cutime``, ``cstime``: a killed service's CPU moves there when the launcher reaps it) and its
living children's. Each share is of the whole machine's capacity over the interval (all cores:
1.0 is every core busy); ``steal_ms`` is the hypervisor's take in core-milliseconds.
"""

from __future__ import annotations

import os
import threading
import time

import numpy as np

CLK_TCK = os.sysconf("SC_CLK_TCK")
SHARES = ("busy", "steal", "run", "bench", "outside")


def machine_jiffies() -> tuple[int, int, int]:
    """(busy, steal, total) jiffies of every core since boot, from ``/proc/stat``."""
    with open("/proc/stat") as f:
        v = [int(x) for x in f.readline().split()[1:9]]
    user, nice, system, idle, iowait, irq, softirq, steal = v
    return user + nice + system + irq + softirq, steal, sum(v)


def _stat(pid: int) -> list[str]:
    with open(f"/proc/{pid}/stat") as f:
        return f.read().rsplit(")", 1)[1].split()


def _children(pid: int) -> list[int]:
    out = []
    for tid in os.listdir(f"/proc/{pid}/task"):
        with open(f"/proc/{pid}/task/{tid}/children") as f:
            out += [int(c) for c in f.read().split()]
    return out


def tree_cpu_s(pid: int) -> float:
    """CPU seconds of ``pid`` and its living descendants, and of the children it has waited for.
    A process that exits between two reads is simply not counted."""
    try:
        s = _stat(pid)
        jiffies = int(s[11]) + int(s[12]) + int(s[13]) + int(s[14])
        kids = _children(pid)
    except (FileNotFoundError, ProcessLookupError, ValueError):
        return 0.0
    return jiffies / CLK_TCK + sum(tree_cpu_s(k) for k in kids)


class CpuSampler(threading.Thread):
    """Samples the shares of :data:`SHARES` every ``period`` s into ``series`` (``t`` is
    ``time.monotonic()`` at the end of each interval) until ``halt`` is set."""

    def __init__(self, run_pid: int, period: float = 0.1):
        super().__init__(daemon=True, name="cpu-share")
        self.run_pid, self.period = run_pid, period
        self.series: dict[str, list[float]] = {k: [] for k in ("t", *SHARES, "steal_ms")}
        self.halt = threading.Event()

    def _read(self) -> tuple[float, int, int, int, float, float]:
        busy, steal, total = machine_jiffies()
        own = os.times()  # this process alone, every thread: the run is its child, counted apart
        return time.monotonic(), busy, steal, total, tree_cpu_s(self.run_pid), own.user + own.system

    def run(self) -> None:
        prev = self._read()
        while not self.halt.wait(self.period):
            cur = self._read()
            cap = (cur[3] - prev[3]) / CLK_TCK  # core-seconds the machine had
            if cap > 0:
                busy, steal = (cur[1] - prev[1]) / CLK_TCK / cap, (cur[2] - prev[2]) / CLK_TCK / cap
                run = max(0.0, cur[4] - prev[4]) / cap
                bench = max(0.0, cur[5] - prev[5]) / cap
                row = {"t": cur[0], "busy": busy, "steal": steal, "run": run, "bench": bench}
                row["outside"] = max(0.0, busy - run - bench)
                row["steal_ms"] = (cur[2] - prev[2]) / CLK_TCK * 1e3
                for k, v in row.items():
                    self.series[k].append(round(v, 4) if k != "t" else v)
            prev = cur

    def relative(self, t0: float) -> dict[str, list[float]]:
        """The series with its times made relative to ``t0``."""
        return {**self.series, "t": [round(t - t0, 3) for t in self.series["t"]]}


def summary(series: dict[str, list[float]]) -> dict:
    """Mean and 95th percentile of each share over the samples (``None`` without samples)."""
    out = {}
    for k in SHARES:
        v = np.asarray(series.get(k, []), dtype=float)
        out[k] = {"mean": round(float(v.mean()), 4), "p95": round(float(np.percentile(v, 95)), 4)} if v.size else None
    return out


def around(series: dict[str, list[float]], times, before: float = 0.5) -> dict:
    """The mean of each share over the sampled intervals that overlap the ``before`` seconds up to
    each of ``times`` (the intervals in which those frames were drawn), all of them together."""
    t = np.asarray(series.get("t", []), dtype=float)
    if t.size < 2 or not len(times):
        return {k: None for k in SHARES}
    end, start = t[1:], t[:-1]  # each sample covers the interval since the one before it
    pick = np.zeros(end.size, bool)
    for x in times:
        pick |= (end >= x - before) & (start <= x)
    if not pick.any():
        return {k: None for k in SHARES}
    return {
        k: round(float(np.asarray(series[k], dtype=float)[1:][pick].mean()), 4) if k in series else None for k in SHARES
    }


def stolen_ms(series: dict[str, list[float]], a, b):
    """Core-milliseconds the hypervisor took between times ``a`` and ``b`` (scalars or arrays):
    each sampled interval's ``steal_ms`` spread evenly over it (0 without samples)."""
    t = np.asarray(series.get("t", []), dtype=float)
    if t.size < 2:
        return np.zeros_like(np.asarray(a, dtype=float))
    cum = np.concatenate([[0.0], np.cumsum(np.asarray(series["steal_ms"], dtype=float)[1:])])
    return np.maximum(np.interp(b, t, cum) - np.interp(a, t, cum), 0.0)
