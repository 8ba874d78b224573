"""The shared-memory point pool: fixed-size slots in one POSIX shared-memory segment per run.

Layout: segment ``<prefix>pool`` (``/dev/shm/<prefix>pool`` on Linux): a header of one uint64
*generation* per slot (padded to 4096 bytes), then ``slots * slot_bytes`` bytes; slot ``i`` starts
at byte ``header_bytes + i * slot_bytes``. The loader increments a slot's generation before it
writes the slot and announces the new value; render checks it before and after copying, so a slot
reused under it (a restarted loader, a lost release) is detected and the copy dropped. A slot holds one node in the GPU layout of
:mod:`protocol.point_layout` (float32 positions relative to the node origin, then the packed
attribute, each section padded to 16 bytes). ``slot_bytes`` is the largest node of every opened
cloud in the widest layout, rounded up to 4096, so any node fits any slot: no fragmentation, and
several clouds share one budget simply by sharing the slots.

Who owns what: the *launcher* creates the segment before it starts the loader and unlinks it when
it stops (it also unlinks anything else in /dev/shm that carries the run's prefix), so a loader
killed with -9 leaves nothing behind and its restart re-attaches to the same segment. The loader
writes slots; render maps the segment and copies a slot to the GPU, then sends ``slot_release``.

Why not ``multiprocessing.shared_memory``: before Python 3.13 every process that *attaches* also
registers the segment with its resource tracker, which unlinks it when that process exits (the
loader's restart would then find no pool). ``_posixshmem`` + ``mmap`` has no such side effect.
"""

from __future__ import annotations

import errno
import mmap
import os
from dataclasses import asdict, dataclass
from pathlib import Path

try:
    import _posixshmem
except ImportError:  # pragma: no cover - Windows
    _posixshmem = None

SHM_DIR = Path("/dev/shm")
PAGE = 4096
BYTES_PER_POINT_MAX = 16  # float32 xyz + rgba8, the widest layout


def _free_bytes() -> int:
    """Bytes free in /dev/shm (0: unknown)."""
    if not SHM_DIR.is_dir():
        return 0
    try:
        st = os.statvfs(SHM_DIR)
    except OSError:
        return 0
    return st.f_bavail * st.f_frsize


class ShmError(OSError):
    """A shared-memory segment could not be created or opened (one sentence)."""


def slot_bytes_for(max_points: int) -> int:
    n = max(1, int(max_points)) * BYTES_PER_POINT_MAX + 32
    return (n + PAGE - 1) // PAGE * PAGE


@dataclass(frozen=True)
class PoolSpec:
    name: str  # segment name without the leading slash
    slots: int
    slot_bytes: int

    @property
    def header_bytes(self) -> int:
        return (self.slots * 8 + PAGE - 1) // PAGE * PAGE

    @property
    def nbytes(self) -> int:
        return self.header_bytes + self.slots * self.slot_bytes

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> PoolSpec:
        return cls(name=str(d["name"]), slots=int(d["slots"]), slot_bytes=int(d["slot_bytes"]))

    @classmethod
    def for_budget(cls, name: str, memory_bytes: int, max_points: int, min_slots: int = 4) -> PoolSpec:
        sb = slot_bytes_for(max_points)
        return cls(name=name, slots=max(min_slots, int(memory_bytes) // sb), slot_bytes=sb)


def _open(name: str, flags: int, mode: int = 0o600) -> int:
    if _posixshmem is not None:
        return _posixshmem.shm_open("/" + name, flags, mode)
    return os.open(str(SHM_DIR / name), flags, mode)  # pragma: no cover


class Pool:
    """A mapped pool. ``slot(i)`` is a writable memoryview of slot i (no copy)."""

    def __init__(self, spec: PoolSpec, mm: mmap.mmap, owner: bool):
        self.spec = spec
        self._mm = mm
        self._view = memoryview(mm)
        self.owner = owner
        import numpy as np

        self.gen = np.frombuffer(self._view[: spec.slots * 8], dtype=np.uint64)  # per-slot generation

    @classmethod
    def create(cls, spec: PoolSpec) -> Pool:
        try:
            fd = _open(spec.name, os.O_CREAT | os.O_EXCL | os.O_RDWR)
        except FileExistsError:
            raise ShmError(f"shared-memory segment {spec.name} already exists (another run?).") from None
        try:
            free = _free_bytes()
            if free and spec.nbytes > free:  # refused before a page is touched (fallocate would fill RAM first)
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            os.ftruncate(fd, spec.nbytes)
            # ftruncate alone reserves nothing on tmpfs: a pool larger than /dev/shm would be accepted
            # and its writer killed by SIGBUS at the first page beyond the space. posix_fallocate
            # reserves every page now, or fails (ENOSPC) before any service starts.
            if hasattr(os, "posix_fallocate"):
                os.posix_fallocate(fd, 0, spec.nbytes)
            mm = mmap.mmap(fd, spec.nbytes)
        except BaseException as exc:  # also Ctrl-C during a long fallocate: no segment left
            os.close(fd)
            unlink(spec.name)
            if not isinstance(exc, OSError):
                raise
            why = exc.strerror or str(exc)
            if exc.errno == errno.ENOSPC:
                why = f"{SHM_DIR} has {_free_bytes() / 2**20:.0f} MiB free"
            raise ShmError(f"cannot create {spec.nbytes / 2**20:.0f} MiB of shared memory ({why}).") from None
        os.close(fd)
        return cls(spec, mm, owner=True)

    @classmethod
    def attach(cls, spec: PoolSpec) -> Pool:
        try:
            fd = _open(spec.name, os.O_RDWR)
        except FileNotFoundError:
            raise ShmError(f"shared-memory segment {spec.name} does not exist (is the launcher running?).") from None
        try:
            size = os.fstat(fd).st_size
            if size < spec.nbytes:
                raise ShmError(f"shared-memory segment {spec.name} is {size} bytes, expected {spec.nbytes}.")
            mm = mmap.mmap(fd, spec.nbytes)
        finally:
            os.close(fd)
        return cls(spec, mm, owner=False)

    def slot(self, i: int) -> memoryview:
        if not 0 <= i < self.spec.slots:
            raise IndexError(f"slot {i} outside pool of {self.spec.slots}")
        start = self.spec.header_bytes + i * self.spec.slot_bytes
        return self._view[start : start + self.spec.slot_bytes]

    def close(self) -> None:
        try:
            del self.gen
            self._view.release()
            self._mm.close()
        except (BufferError, ValueError):
            pass  # a numpy view still points into it; the mapping goes with the process


def unlink(name: str) -> bool:
    try:
        if _posixshmem is not None:
            _posixshmem.shm_unlink("/" + name)
        else:  # pragma: no cover
            os.unlink(SHM_DIR / name)
        return True
    except FileNotFoundError:
        return False


def segments(prefix: str) -> list[str]:
    """Names of existing segments that start with ``prefix`` (Linux: a /dev/shm listing)."""
    if not SHM_DIR.is_dir():
        return []
    return sorted(p.name for p in SHM_DIR.iterdir() if p.name.startswith(prefix))


def unlink_prefix(prefix: str) -> list[str]:
    """Unlink every segment carrying ``prefix``: the launcher's cleanup, also after kill -9."""
    if not prefix or len(prefix) < 6:
        raise ValueError("refusing to unlink segments by a short prefix")
    gone = []
    for name in segments(prefix):
        if unlink(name):
            gone.append(name)
    return gone
