"""First-fit allocator of point ranges inside the one large vertex buffer pool.

All resident nodes live in one position buffer and one attribute buffer, so one
multi-draw-indirect call can draw every node (each draw command is just ``first, count``). This
module only manages the index space: a sorted free list of ``(start, size)`` ranges, first fit on
allocation, coalescing with both neighbours on free. Uploads and evictions happen a few times per
frame at most, so a Python list with bisect is fast enough and easy to check.
"""

from __future__ import annotations

import bisect


class RangeAllocator:
    """Point ranges ``[start, start + size)`` out of ``capacity`` points."""

    def __init__(self, capacity: int):
        if capacity <= 0:
            raise ValueError("the point pool needs a positive capacity.")
        self.capacity = int(capacity)
        self._starts: list[int] = [0]
        self._sizes: list[int] = [self.capacity]
        self._used: dict[int, int] = {}

    @property
    def free_points(self) -> int:
        return self.capacity - sum(self._used.values())

    @property
    def largest_free(self) -> int:
        return max(self._sizes, default=0)

    @property
    def used_points(self) -> int:
        return self.capacity - self.free_points

    def alloc(self, size: int) -> int | None:
        """Start of a free range of ``size`` points (first fit), or None when none is large enough."""
        size = int(size)
        if size <= 0:
            raise ValueError("allocation size must be positive.")
        for i, free in enumerate(self._sizes):
            if free >= size:
                start = self._starts[i]
                if free == size:
                    del self._starts[i], self._sizes[i]
                else:
                    self._starts[i] += size
                    self._sizes[i] -= size
                self._used[start] = size
                return start
        return None

    def free(self, start: int) -> None:
        """Return the range that :meth:`alloc` handed out at ``start``."""
        size = self._used.pop(start)
        i = bisect.bisect_left(self._starts, start)
        # merge with the previous free range
        if i > 0 and self._starts[i - 1] + self._sizes[i - 1] == start:
            i -= 1
            self._sizes[i] += size
        else:
            self._starts.insert(i, start)
            self._sizes.insert(i, size)
        # merge with the next free range
        if i + 1 < len(self._starts) and self._starts[i] + self._sizes[i] == self._starts[i + 1]:
            self._sizes[i] += self._sizes[i + 1]
            del self._starts[i + 1], self._sizes[i + 1]

    def free_ranges(self) -> list[tuple[int, int]]:
        return list(zip(self._starts, self._sizes))
