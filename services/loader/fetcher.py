"""Remote node reads on worker threads, retried with backoff, so the loader's loop never waits.

Why threads: a node of a remote dataset is a few ranged requests, each a round trip (tens of ms on
object storage, and a stalled or dropped connection takes a timeout). Were they made on the
loader's loop, its heartbeats would stop (the launcher restarts a silent service) and no request
from lod would be read meanwhile. Here the loop submits the first queued nodes (several at once:
round trips overlap), takes those that arrived, and goes on; render keeps drawing what is
resident whatever the network does.

A transient failure (a timeout, a dropped connection, a 5xx) is tried again after a pause that
doubles up to :data:`MAX_BACKOFF_S`, for as long as lod still wants the node; a permanent one (the
object is gone, access denied, the server refused) is returned like any node that does not read.
"""

from __future__ import annotations

import time
from concurrent.futures import Future, ThreadPoolExecutor

from protocol.dataset_errors import StorageError

WORKERS = 4
IN_FLIGHT = 8  # nodes fetched at once (and fetched ones kept until the loop takes them)
FIRST_BACKOFF_S = 0.25
MAX_BACKOFF_S = 8.0


class NodeFetcher:
    def __init__(self, log, workers: int = WORKERS, in_flight: int = IN_FLIGHT):
        self.log = log
        self.workers = workers
        self.pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="fetch")
        self.in_flight = in_flight
        self.running: dict[tuple, Future] = {}
        self.ready: dict[tuple, object] = {}  # key -> a record batch
        self.failed: dict[tuple, Exception] = {}  # key -> a permanent error
        self.retry_at: dict[tuple, tuple[int, float]] = {}  # key -> (failures so far, when to try again)
        self.stats = {"fetched": 0, "retries": 0, "fetch_errors": 0}

    def busy(self) -> int:
        return len(self.running) + len(self.ready)

    def want(self, key: tuple, read) -> None:
        """Start ``read()`` for ``key`` unless it is running, done, or waiting out its backoff."""
        if key in self.running or key in self.ready or key in self.failed or self.busy() >= self.in_flight:
            return
        failures, due = self.retry_at.get(key, (0, 0.0))
        if time.monotonic() < due:
            return
        self.running[key] = self.pool.submit(read)

    def harvest(self) -> None:
        for key, fut in list(self.running.items()):
            if not fut.done():
                continue
            del self.running[key]
            exc = fut.exception()
            if exc is None:
                self.ready[key] = fut.result()
                self.retry_at.pop(key, None)
                self.stats["fetched"] += 1
            elif isinstance(exc, StorageError) and exc.transient:
                failures = self.retry_at.get(key, (0, 0.0))[0] + 1
                pause = min(FIRST_BACKOFF_S * 2 ** (failures - 1), MAX_BACKOFF_S)
                self.retry_at[key] = (failures, time.monotonic() + pause)
                self.stats["retries"] += 1
                if failures == 1 or failures % 10 == 0:
                    self.log.warning("%s (try %d; again in %.2f s)", exc, failures, pause)
            else:
                self.failed[key] = exc
                self.stats["fetch_errors"] += 1

    def take(self, key: tuple):
        """The fetched batch of ``key`` (once), or None; raises the permanent error of a failed one."""
        if key in self.failed:
            raise self.failed.pop(key)
        return self.ready.pop(key, None)

    def forget(self, wanted: set) -> None:
        """Drop fetched batches and backoff entries of nodes no longer wanted."""
        for d in (self.ready, self.retry_at):
            for key in [k for k in d if k not in wanted]:
                del d[key]

    def close(self) -> None:
        self.pool.shutdown(wait=False, cancel_futures=True)
