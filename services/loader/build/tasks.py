"""The out-of-core build's two kinds of task, as plain functions of picklable jobs.

A distribute task routes one block of input records (a range of one input file, or of the
input-order spill) down the top tree's split planes and writes one fragment file per bucket it
touched; a bucket task reads its fragments in block order and builds the bucket's subtree. The
same functions run in the build's own thread pool and on Dask workers (services.loader.build.
executors): a job names only files and arrays, never an open reader, and running a job twice
writes the same bytes, so a task lost with its worker can simply run again.

Blocks are contiguous ranges of the input in input order and a fragment keeps its block's records
in input order, so a bucket's records arrive in exactly the order one serial pass over the input
would have written them: the dataset does not depend on how many tasks ran, where, or in what
order they finished.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from services.loader.synth_source import is_synth, open_synth
from services.runtime.errors import UserError

from . import kernels
from .subtree import SubtreeResult, build_subtree

#: records routed per kernel call inside a block (bounds the routing's own working memory)
ROUTE_POINTS = 1 << 18


@dataclass(frozen=True)
class InputSpec:
    """What opens the build's inputs again, in a worker process, exactly as the client did."""

    paths: tuple[str, ...]
    strict: bool = False
    attributes: tuple[str, ...] | None = None
    scale: float | None = None
    columns: str | None = None


@dataclass(frozen=True)
class TopRouting:
    """The top tree's arrays that route a point to its bucket (see kernels.assign_buckets)."""

    axis: np.ndarray
    split: np.ndarray
    child_lo: np.ndarray
    child_hi: np.ndarray
    bucket: np.ndarray
    buckets: int
    inside: np.ndarray  # (nodes, 6) int64: each node's open box (partition.open_boxes)

    def assign(self, x: np.ndarray, y: np.ndarray, z: np.ndarray, first_index: int) -> np.ndarray:
        """Each point's bucket (int32); ``first_index`` numbers the first point in the whole input
        (ties on a split plane go by it)."""
        ids = np.empty(len(x), np.int32)
        kernels.assign_buckets(
            x, y, z, first_index, self.axis, self.split, self.child_lo, self.child_hi, self.bucket, self.inside, ids
        )
        return ids


@dataclass(frozen=True)
class DistributeJob:
    index: int  # block number: fragments are concatenated in this order
    path: str  # an uncompressed LAS file or the input-order spill
    byte_offset: int  # first record of the block
    count: int  # records in the block
    dtype: np.dtype  # the raw record
    shift: tuple[int, int, int]  # whole grid steps added to X, Y, Z (tiles on the first tile's grid)
    index_base: int  # the block's first record's index in the whole input (breaks ties on planes)
    source: str  # the input file the records come from, for messages
    routing: TopRouting
    spill_dir: str


@dataclass(frozen=True)
class BucketJob:
    """A bucket's fragments are named by block, not listed by path: a billion points make some
    350,000 fragments, whose path strings alone would outweigh the build's other bookkeeping."""

    bucket: int
    spill_dir: str
    blocks: np.ndarray  # int32: the blocks that wrote a fragment of this bucket, in block order
    counts: np.ndarray  # int64: each of those fragments' records
    dtype: np.dtype
    inputs: InputSpec
    leaf_size: int
    sample_target: int
    out_path: str


def fragment_path(spill_dir: str, block: int, bucket: int) -> str:
    return os.path.join(spill_dir, f"f{block:05d}-{bucket:04d}.raw")


def distribute_block(job: DistributeJob) -> np.ndarray:
    """Route one block; returns its record count per bucket (the fragments' lengths)."""
    r = job.routing
    parts: list[tuple[np.ndarray, np.ndarray]] = []  # (records sorted by bucket, bucket starts)
    done = 0
    for chunk in _block_records(job):
        n = len(chunk)
        if any(job.shift):
            _shift(chunk, job.shift, job.source)
        ids = r.assign(chunk["X"], chunk["Y"], chunk["Z"], job.index_base + done)  # strided: no copies
        order, first = kernels.counting_sort(ids, r.buckets)
        del ids
        rows = np.take(chunk.view(np.uint8).reshape(n, -1), order, axis=0)
        del chunk, order
        parts.append((rows, first))
        done += n
    counts = np.zeros(r.buckets, np.int64)
    for _, first in parts:
        counts += first[1:] - first[:-1]
    for b in np.flatnonzero(counts):
        with open(fragment_path(job.spill_dir, job.index, int(b)), "wb") as out:
            for rows, first in parts:
                if first[b + 1] > first[b]:
                    out.write(rows[first[b] : first[b + 1]].data)
    return counts


def _block_records(job: DistributeJob) -> Iterator[np.ndarray]:
    """The block's records, ``ROUTE_POINTS`` at a time: read from its file, or generated when the
    input is a ``synth:`` spec (whose records sit at ``byte_offset`` of the file it stands for)."""
    if is_synth(job.path):
        town = _town(job.path)
        start = job.byte_offset // job.dtype.itemsize
        for done in range(0, job.count, ROUTE_POINTS):
            yield town.records(start + done, min(ROUTE_POINTS, job.count - done))
        return
    with open(job.path, "rb") as fh:
        fh.seek(job.byte_offset)
        done = 0
        while done < job.count:
            n = min(ROUTE_POINTS, job.count - done)
            chunk = np.empty(n, job.dtype)
            got = fh.readinto(chunk.view(np.uint8))
            if got != n * job.dtype.itemsize:
                raise UserError(f"{job.source}: truncated: its point records end early (read {got:,} bytes short).")
            yield chunk
            done += n


_towns: dict[str, object] = {}
KEPT_TOWNS = 2


def _town(spec: str):
    """The generator of a ``synth:`` input: the build's own (lent with its inputs), or a worker's,
    laid out once (which takes seconds and ~50 MB at 1e9)."""
    with _opened_lock:
        town = _towns.get(spec)
        if town is None:
            while len(_towns) >= KEPT_TOWNS:  # a long-lived Dask worker sees many builds
                _towns.pop(next(iter(_towns)))
            town = _towns[spec] = open_synth(spec).town
        return town


def _shift(chunk: np.ndarray, shift: tuple[int, int, int], source: str) -> None:
    for a, c in enumerate(("X", "Y", "Z")):
        if not shift[a]:
            continue
        moved = chunk[c].astype(np.int64) + shift[a]
        if moved.min() < -(2**31) or moved.max() > 2**31 - 1:
            raise UserError(f"{source}: its points do not fit the shared 32-bit grid of the tiles.")
        chunk[c] = moved


def fragments(job: BucketJob) -> Iterator[tuple[str, int]]:
    """(path, records) of the bucket's fragments, in block order."""
    for k, n in zip(job.blocks.tolist(), job.counts.tolist(), strict=True):
        yield fragment_path(job.spill_dir, k, job.bucket), n


def root_path(spill_dir: str, bucket: int) -> str:
    return os.path.join(spill_dir, f"root-{bucket:04d}.npz")


def read_bucket(job: BucketJob) -> np.ndarray:
    raw = np.empty(int(job.counts.sum()), job.dtype)
    view = raw.view(np.uint8)
    at = 0
    for path, n in fragments(job):
        size = n * job.dtype.itemsize
        with open(path, "rb") as fh:
            if fh.readinto(view[at : at + size]) != size:
                raise OSError(f"{path}: a spill fragment is shorter than the build wrote it")
        at += size
    return raw


class FileFlusher:
    """Syncs each finished node file to the disk and drops it from the page cache, on a thread of
    its own.

    Why: a billion-point build writes 37 GB of node files it never reads again. Left in the page
    cache they pushed out the spill fragments the next buckets read (half of those reads went to
    the disk), and their writeback came in bursts that held the bucket reads up for seconds, both
    build threads waiting. Synced as each file is done, the writeback is steady and the cache
    keeps the spill; and a dataset is published (renamed into place) only once its files are on
    the disk, so a crash after the rename cannot leave it with truncated node files.
    """

    def __init__(self):
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="pcvr-flush")
        self._pending: list = []

    def retire(self, path: str) -> None:
        self._pending.append(self._pool.submit(_sync_and_drop, path))

    def close(self, check: bool = True) -> None:
        """Waits for every file; with ``check``, raises the first error (a full disk shows here)."""
        pending, self._pending = self._pending, []
        try:
            for f in pending if check else ():
                f.result()
        finally:
            self._pool.shutdown(wait=True, cancel_futures=True)


def _sync_and_drop(path: str) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fdatasync(fd)
        os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)
    finally:
        os.close(fd)


def build_bucket(
    job: BucketJob, reader: BucketReader | None = None, flusher: FileFlusher | None = None
) -> SubtreeResult:
    """Build one bucket's subtree from its fragments (which the caller removes once it has the
    result: a task that runs again after a lost worker finds them still there).

    The subtree's root points wait in the spill for the top of the tree, which samples them only
    once every bucket is built: a thousand buckets' roots held in memory until then would take
    their share of the memory limit from the buckets being built."""
    raw = read_bucket(job) if reader is None else reader.take(job)
    src = worker_inputs(job.inputs)
    r = build_subtree(raw, src.decode, src.attributes, job.leaf_size, job.sample_target, job.out_path)
    del raw
    if flusher is not None and r.file is not None:
        flusher.retire(r.file)
    r.spill_root(root_path(job.spill_dir, job.bucket))
    return r


_opened: dict[InputSpec, object] = {}
_opened_lock = threading.Lock()


def worker_inputs(spec: InputSpec):
    """The inputs opened once per process (decode needs each format's reader, not just bytes)."""
    with _opened_lock:
        src = _opened.get(spec)
        if src is None:
            from .inputs import open_inputs

            src = open_inputs(
                list(spec.paths), strict=spec.strict, attributes=spec.attributes, scale=spec.scale, columns=spec.columns
            )
            _opened[spec] = src
        return src


def lend_inputs(spec: InputSpec, src) -> None:
    """The build's own process already has its inputs open: its tasks use those."""
    with _opened_lock:
        _opened[spec] = src
        for s in src.sources:
            if is_synth(s.info.path):
                _towns[s.info.path] = s.town


def forget_inputs(spec: InputSpec) -> None:
    with _opened_lock:
        src = _opened.pop(spec, None)
        for s in getattr(src, "sources", ()):
            _towns.pop(s.info.path, None)


class BucketReader:
    """Reads the buckets' fragments in the order their builds start, ``ahead`` buckets early, on
    a thread of its own.

    Why: at a billion points the spill outgrows the page cache, and each build read its bucket
    from disk first (~14 % of a build thread's time, the CPU idle meanwhile). Read here, a
    bucket is in memory when a build thread starts it; ``ahead`` raw buckets is what that costs
    (the caller budgets it). A build started out of order reads its own bucket.
    """

    def __init__(self, jobs: list[BucketJob], ahead: int):
        self._jobs, self._next = jobs, 0
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="pcvr-read")
        self._read: dict[int, object] = {}
        self._lock = threading.Lock()
        with self._lock:
            for _ in range(ahead):
                self._read_next()

    def _read_next(self) -> None:
        if self._next < len(self._jobs):
            job = self._jobs[self._next]
            self._read[job.bucket] = self._pool.submit(read_bucket, job)
            self._next += 1

    def take(self, job: BucketJob) -> np.ndarray:
        """The bucket's records (read ahead, or now); starts reading the next bucket."""
        with self._lock:
            future = self._read.pop(job.bucket, None)
            self._read_next()
        return read_bucket(job) if future is None else future.result()

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)
        self._read.clear()


def remove_fragments(job: BucketJob) -> None:
    for path, _ in fragments(job):
        Path(path).unlink(missing_ok=True)
