"""What each phase of a build cost: wall and CPU time, its own memory peak, and its disk traffic.

Why per phase: a build that slows or outgrows its limit at a billion points does so in one phase
(routing, the subtree builds, the assembly of the top), and the cause differs (CPU, the page
cache, bookkeeping that grows with the bucket count); one total says neither which nor why.

Memory is the anonymous part of this process's resident set (statm resident - shared), sampled
every few milliseconds: VmHWM also counts the pages of shared libraries (numba's LLVM alone is
~100 MB) that this process happened to fault in, which depends on what the page cache holds; the
memory the build itself allocates, which --memory-limit governs, is the anonymous part.

Disk traffic comes from /proc/self/io: ``read_bytes`` counts what this process read from the
block device, ``rchar`` what its reads asked for, so their ratio is how much the page cache missed.
``io_stall`` is the machine's I/O pressure (PSI, /proc/pressure/io "some"): seconds during which
at least one task waited on I/O. On a Dask cluster the workers' traffic is theirs, not counted.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass


@dataclass(frozen=True)
class PhaseCost:
    seconds: float
    cpu_seconds: float  # this process, all threads
    peak_anon: int  # bytes
    disk_read: int  # bytes read from the block device (page-cache misses)
    disk_written: int  # bytes sent to the block device (written back by this process)
    read_asked: int  # bytes read calls asked for, from the cache or the disk
    io_stall: float  # seconds some task on the machine waited on I/O

    def to_json(self) -> dict:
        return {k: round(v, 3) if isinstance(v, float) else v for k, v in asdict(self).items()}


def _proc_io() -> dict[str, int]:
    try:
        with open("/proc/self/io") as fh:
            return {k: int(v) for k, v in (line.split(":") for line in fh)}
    except (OSError, ValueError):
        return {}


def _io_stall_us() -> int:
    try:
        with open("/proc/pressure/io") as fh:
            return int(fh.readline().rsplit("total=", 1)[1])
    except (OSError, IndexError, ValueError):
        return 0


def _anon_bytes() -> int | None:
    """None where /proc/self/statm cannot be read (not Linux)."""
    try:
        with open("/proc/self/statm") as fh:
            f = fh.read().split()
        return (int(f[1]) - int(f[2])) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, IndexError, ValueError):
        return None


class PhaseMeter:
    """``with meter.phase(name):`` around each phase; ``peak`` is the most seen over all of them."""

    def __init__(self, every_s: float = 0.005):
        self.costs: dict[str, PhaseCost] = {}
        self.peak = 0
        self._phase_peak = 0
        self._stop = threading.Event()
        self._every = every_s
        self._thread = threading.Thread(target=self._sample, name="pcvr-build-memory", daemon=True)

    def _sample(self) -> None:
        while not self._stop.is_set():
            anon = _anon_bytes()
            if anon is None:
                return
            self.peak = max(self.peak, anon)
            self._phase_peak = max(self._phase_peak, anon)
            self._stop.wait(self._every)

    def __enter__(self) -> PhaseMeter:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()

    @contextmanager
    def phase(self, name: str) -> Iterator[None]:
        io0, stall0 = _proc_io(), _io_stall_us()
        t0, c0 = time.perf_counter(), time.process_time()
        self._phase_peak = _anon_bytes() or 0
        yield
        io1 = _proc_io()
        self.costs[name] = PhaseCost(
            seconds=time.perf_counter() - t0,
            cpu_seconds=time.process_time() - c0,
            peak_anon=self._phase_peak,
            disk_read=io1.get("read_bytes", 0) - io0.get("read_bytes", 0),
            disk_written=io1.get("write_bytes", 0) - io0.get("write_bytes", 0),
            read_asked=io1.get("rchar", 0) - io0.get("rchar", 0),
            io_stall=(_io_stall_us() - stall0) / 1e6,
        )

    def seconds(self) -> dict[str, float]:
        return {k: c.seconds for k, c in self.costs.items()}


def describe(costs: dict[str, PhaseCost]) -> str:
    """One line per phase for the build's log."""
    lines = []
    for name, c in costs.items():
        missed = f"{min(c.disk_read / c.read_asked, 1.0):4.0%}" if c.read_asked > 64 << 20 else "   -"
        lines.append(
            f"{name:<10} {c.seconds:8.1f} s  cpu {c.cpu_seconds:8.1f} s  peak {c.peak_anon / 2**20:6.0f} MB  "
            f"disk read {c.disk_read / 2**30:6.2f} GiB ({missed} of reads)  "
            f"written {c.disk_written / 2**30:6.2f} GiB  io stall {c.io_stall:6.1f} s"
        )
    return "\n".join(lines)
