"""A bounded local disk cache of byte blocks fetched from remote datasets (LRU by size).

Why on disk: a remote node costs a round trip and its bytes on the wire; a second run over the
same dataset (or a loader restarted in the middle of one) should read them locally. Why blocks
keyed by exact byte range: readers ask for the same ranges each time (a node's record batch
metadata, the buffers of the columns a colour scheme needs), so a range is the natural unit and
nothing is ever assembled from pieces of different fetches.

Crash safety: a block is written to a temporary file in the cache directory and renamed over its
name only when complete, and every block file carries a header with its length and CRC-32, so a
file cut short or zero-filled by a crash (a rename can outlive unflushed data) reads as a miss and
is removed, never as valid bytes. Temporary files a killed process left behind are swept when a
cache opens.

Several processes of one run share the directory (each keeps its own index of what is there): a
block another process evicted is a miss, and the size bound is kept within a block or two.
"""

from __future__ import annotations

import hashlib
import os
import struct
import threading
import time
import zlib
from collections import OrderedDict
from pathlib import Path

MAGIC = b"PCVRBLK1"
HEADER = struct.Struct("<8sQI")  # magic, payload length, crc32 of the payload
TMP_PREFIX = ".tmp-"
STALE_TMP_S = 3600.0  # a temporary file older than this belongs to no live writer
DEFAULT_SIZE = 2 * 2**30


def default_cache_dir() -> Path:
    """``$PCVR_CACHE_DIR``, else ``$XDG_CACHE_HOME/pcvr/blocks`` (``~/.cache/pcvr/blocks``)."""
    env = os.environ.get("PCVR_CACHE_DIR")
    if env:
        return Path(env)
    return Path(os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache")) / "pcvr" / "blocks"


def default_cache() -> BlockCache:
    """The cache ``$PCVR_CACHE_DIR`` and ``$PCVR_CACHE_SIZE`` name (``pcvr ... --cache-dir
    --cache-size`` set them), else ``~/.cache/pcvr/blocks`` bounded at 2 GiB."""
    size = os.environ.get("PCVR_CACHE_SIZE")
    try:
        max_bytes = parse_size(size) if size else DEFAULT_SIZE
    except ValueError:
        max_bytes = DEFAULT_SIZE
    return BlockCache(default_cache_dir(), max_bytes)


def parse_size(text: str | int) -> int:
    """``512M``, ``2G``, ``0`` (no cache) or a byte count; ValueError with one sentence otherwise."""
    if isinstance(text, int):
        return text
    t = str(text).strip().upper().removesuffix("B")
    mult = {"K": 2**10, "M": 2**20, "G": 2**30, "T": 2**40}.get(t[-1:], 1)
    try:
        value = float(t[:-1] if mult > 1 else t) * mult
    except ValueError:
        raise ValueError(f"a cache size is a byte count such as 512M or 2G, not {text!r}.") from None
    if value < 0:
        raise ValueError(f"a cache size cannot be negative ({text!r}).")
    return int(value)


class BlockCache:
    """Blocks under ``root``, at most ``max_bytes`` in all (oldest used evicted first)."""

    def __init__(self, root: str | os.PathLike, max_bytes: int = DEFAULT_SIZE):
        self.root = Path(root)
        self.max_bytes = int(max_bytes)
        self.root.mkdir(parents=True, exist_ok=True, mode=0o700)
        self._lock = threading.RLock()  # the loader's fetch threads share one cache
        self._index: OrderedDict[str, int] = OrderedDict()  # file name -> size on disk, oldest first
        self.total = 0
        self._scan()

    def _scan(self) -> None:
        now = time.time()
        found = []
        for entry in os.scandir(self.root):
            try:
                st = entry.stat()
            except FileNotFoundError:
                continue
            if entry.name.startswith(TMP_PREFIX):
                if now - st.st_mtime > STALE_TMP_S:
                    _unlink(entry.path)
                continue
            found.append((st.st_mtime, entry.name, st.st_size))
        for _, name, size in sorted(found):
            self._index[name] = size
            self.total += size

    @staticmethod
    def name(key: str) -> str:
        return hashlib.sha256(key.encode()).hexdigest()[:40]

    def get(self, key: str) -> bytes | None:
        with self._lock:
            return self._get(key)

    def put(self, key: str, data: bytes) -> None:
        with self._lock:
            self._put(key, data)

    def _get(self, key: str) -> bytes | None:
        name = self.name(key)
        path = self.root / name
        try:
            with open(path, "rb") as f:
                raw = f.read()
        except FileNotFoundError:
            self._forget(name)
            return None
        if len(raw) < HEADER.size:
            return self._invalid(name)
        magic, length, crc = HEADER.unpack_from(raw)
        payload = memoryview(raw)[HEADER.size :]
        if magic != MAGIC or length != len(payload) or zlib.crc32(payload) != crc:
            return self._invalid(name)
        try:
            os.utime(path)  # recently used: last to be evicted (also by the other processes' scans)
        except FileNotFoundError:
            pass
        if name in self._index:
            self._index.move_to_end(name)
        else:
            self._index[name] = len(raw)
            self.total += len(raw)
        return bytes(payload)

    def _put(self, key: str, data: bytes) -> None:
        if self.max_bytes <= 0 or HEADER.size + len(data) > self.max_bytes:
            return
        name = self.name(key)
        tmp = self.root / f"{TMP_PREFIX}{os.getpid()}-{name}"
        try:
            with open(tmp, "wb") as f:
                f.write(HEADER.pack(MAGIC, len(data), zlib.crc32(data)))
                f.write(data)
            os.replace(tmp, self.root / name)
        except OSError:  # a full or read-only cache disk: the read goes on uncached
            _unlink(tmp)
            return
        self._forget(name)
        self._index[name] = HEADER.size + len(data)
        self.total += HEADER.size + len(data)
        self._evict()

    def _evict(self) -> None:
        while self.total > self.max_bytes and self._index:
            name, size = self._index.popitem(last=False)
            self.total -= size
            _unlink(self.root / name)

    def _forget(self, name: str) -> None:
        size = self._index.pop(name, None)
        if size is not None:
            self.total -= size

    def _invalid(self, name: str) -> None:
        self._forget(name)
        _unlink(self.root / name)
        return None


def _unlink(path) -> None:
    try:
        os.unlink(path)
    except OSError:
        pass
