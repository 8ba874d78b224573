"""The loader's book-keeping of the shared-memory pool: which slot holds which node, LRU order.

A slot is FREE, PINNED (written and announced to render, which has not copied it yet: it must not
be overwritten) or CACHED (render released it; the node's bytes stay there and can be announced
again without touching the disk, until the slot is needed for another node: LRU eviction). Keys
are ``(cloud, node, layout)``: the same node in another colour layout is another entry. Every
cloud shares the same slots, so they share one memory budget.

Pure Python, no sockets: the service drives it and tests exercise it directly.
"""

from __future__ import annotations

import time
from collections import OrderedDict

FREE, PINNED, CACHED = 0, 1, 2

Key = tuple  # (cloud, node, layout)


class SlotTable:
    def __init__(self, slots: int):
        self.n = slots
        self.state = [FREE] * slots
        self.key: list[Key | None] = [None] * slots
        self.released_at = [0.0] * slots
        self.by_key: dict[Key, int] = {}
        self.lru: OrderedDict[int, None] = OrderedDict()  # CACHED slots, oldest first
        self.free = list(range(slots - 1, -1, -1))
        self.evictions = 0

    def lookup(self, key: Key) -> int | None:
        return self.by_key.get(key)

    def acquire(self) -> int | None:
        """A slot to write into: a free one, else the least recently released; None if all pinned."""
        if self.free:
            return self.free.pop()
        if not self.lru:
            return None
        slot, _ = self.lru.popitem(last=False)
        old = self.key[slot]
        if old is not None:
            self.by_key.pop(old, None)
        self.key[slot] = None
        self.state[slot] = FREE
        self.evictions += 1
        return slot

    def give_back(self, slot: int) -> None:
        """A slot acquired but not written (the read failed, or the send would block)."""
        old = self.key[slot]
        if old is not None:
            self.by_key.pop(old, None)
        self.lru.pop(slot, None)
        self.key[slot] = None
        self.state[slot] = FREE
        self.free.append(slot)

    def pin(self, slot: int, key: Key) -> None:
        self.lru.pop(slot, None)
        old = self.key[slot]
        if old is not None and old != key:
            self.by_key.pop(old, None)
        self.key[slot] = key
        self.by_key[key] = slot
        self.state[slot] = PINNED

    def release(self, slot: int, now: float | None = None) -> None:
        if 0 <= slot < self.n and self.state[slot] == PINNED:
            self.state[slot] = CACHED
            self.released_at[slot] = time.monotonic() if now is None else now
            self.lru[slot] = None
            self.lru.move_to_end(slot)

    def release_all(self) -> int:
        pinned = [i for i in range(self.n) if self.state[i] == PINNED]
        for i in pinned:
            self.release(i)
        return len(pinned)

    def counts(self) -> dict[str, int]:
        pinned = sum(1 for s in self.state if s == PINNED)
        cached = len(self.lru)
        return {"free": self.n - pinned - cached, "pinned": pinned, "cached": cached, "evictions": self.evictions}
