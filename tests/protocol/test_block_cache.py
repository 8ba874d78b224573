"""protocol.block_cache: blocks come back as written, the cache stays under its size (oldest used
evicted first), and a block cut short or zero-filled by a crash reads as a miss, never as data."""

from __future__ import annotations

import os
import time

import pytest

from protocol.block_cache import TMP_PREFIX, BlockCache, parse_size


def test_blocks_round_trip_and_the_least_recently_used_go_first(tmp_path):
    cache = BlockCache(tmp_path, max_bytes=3 * 1100)
    for k in "abc":
        cache.put(k, k.encode() * 1000)
    assert cache.get("a") == b"a" * 1000  # a is now the most recently used
    cache.put("d", b"d" * 1000)
    assert cache.get("b") is None and cache.get("a") == b"a" * 1000 and cache.get("d") == b"d" * 1000
    assert cache.total <= cache.max_bytes
    again = BlockCache(tmp_path, max_bytes=3 * 1100)  # another process: the same blocks, the same bound
    assert again.get("c") == b"c" * 1000 and again.total == cache.total


@pytest.mark.parametrize("damage", ["cut", "zeros", "empty"])
def test_a_damaged_block_is_a_miss_and_is_removed(tmp_path, damage):
    cache = BlockCache(tmp_path, max_bytes=1 << 20)
    cache.put("k", os.urandom(5000))
    path = tmp_path / cache.name("k")
    raw = path.read_bytes()
    path.write_bytes({"cut": raw[:3000], "zeros": bytes(len(raw)), "empty": b""}[damage])
    assert cache.get("k") is None and not path.exists()


def test_a_killed_writer_leaves_no_block_and_its_stale_temporary_is_swept(tmp_path):
    stale = tmp_path / f"{TMP_PREFIX}123-{BlockCache.name('k')}"
    stale.write_bytes(b"half a block")
    old = time.time() - 7200
    os.utime(stale, (old, old))
    cache = BlockCache(tmp_path, max_bytes=1 << 20)
    assert cache.get("k") is None and not stale.exists()


def test_sizes_parse_or_say_what_a_size_is():
    assert parse_size("512M") == 512 * 2**20 and parse_size("2G") == 2 * 2**30 and parse_size("0") == 0
    with pytest.raises(ValueError, match="a cache size is a byte count such as 512M"):
        parse_size("lots")
