"""The point-range allocator: first fit, coalescing, refusal when no range is large enough."""

import numpy as np
import pytest

from services.render.pipeline.pool import RangeAllocator


def test_first_fit_and_full():
    a = RangeAllocator(100)
    assert a.alloc(40) == 0
    assert a.alloc(40) == 40
    assert a.alloc(30) is None  # 20 left
    assert a.alloc(20) == 80
    assert a.free_points == 0


def test_free_coalesces_both_sides():
    a = RangeAllocator(90)
    s = [a.alloc(30) for _ in range(3)]
    a.free(s[0])
    a.free(s[2])
    assert a.largest_free == 30
    a.free(s[1])
    assert a.free_ranges() == [(0, 90)]


def test_reuses_holes_first_fit():
    a = RangeAllocator(100)
    _, y, _ = a.alloc(10), a.alloc(50), a.alloc(10)
    a.free(y)
    assert a.alloc(20) == 10  # first hole that fits
    assert a.alloc(30) == 30
    assert a.alloc(1) == 70


def test_random_workload_never_overlaps():
    rng = np.random.default_rng(1)
    a = RangeAllocator(10_000)
    live: dict[int, int] = {}
    for _ in range(3000):
        if live and rng.random() < 0.45:
            start = list(live)[rng.integers(len(live))]
            a.free(start)
            del live[start]
        else:
            n = int(rng.integers(1, 400))
            s = a.alloc(n)
            if s is not None:
                live[s] = n
        spans = sorted(live.items())
        for (s0, n0), (s1, _) in zip(spans, spans[1:]):
            assert s0 + n0 <= s1
        assert a.free_points == 10_000 - sum(live.values())
        assert sum(n for _, n in a.free_ranges()) == a.free_points


def test_bad_sizes():
    with pytest.raises(ValueError):
        RangeAllocator(0)
    with pytest.raises(ValueError):
        RangeAllocator(10).alloc(0)
