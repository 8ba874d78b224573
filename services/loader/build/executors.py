"""Where the build's tasks run: this process's thread pool, or a dask.distributed cluster.

Both run the same task functions (services.loader.build.tasks) on the same jobs and hand the
results back as they finish, so the build's own code does not know which one it has. Dask is
imported only for ``--scheduler`` (it is the optional ``dask`` extra).
"""

from __future__ import annotations

import logging
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait

from services.runtime.errors import UserError

LOCAL_PREFIX = "local:"
#: the longest a failed build waits for its cancelled Dask tasks to stop running
SETTLE_S = 120.0
#: a worker's task states in which the task's function may still be running
_RUNNING = frozenset({"executing", "long-running", "cancelled", "resumed"})


class LocalExecutor:
    """``workers`` threads in this process (the numba kernels and file I/O release the GIL)."""

    dashboard_link: str | None = None
    remote = False

    def __init__(self, workers: int):
        self._pool = ThreadPoolExecutor(max_workers=max(workers, 1), thread_name_prefix="pcvr-build")

    def run(self, fn: Callable, jobs: Sequence) -> Iterator[tuple[int, object]]:
        """(job index, result) as each job finishes; the first error is raised and the jobs not
        yet started are dropped."""
        pending = {self._pool.submit(fn, j): i for i, j in enumerate(jobs)}
        try:
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for f in done:
                    i = pending.pop(f)
                    yield i, f.result()
        finally:
            for f in pending:
                f.cancel()
            wait(pending)

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


class DaskExecutor:
    """A dask.distributed client: of the cluster at ``address``, or of a LocalCluster of N worker
    processes started for this build (``local:N``)."""

    remote = True

    def __init__(self, address: str):
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise UserError(
                "--scheduler needs dask.distributed, which is not installed (pip install 'pcvr[dask]')."
            ) from None
        self._cluster = None
        if address.startswith(LOCAL_PREFIX):
            n = address[len(LOCAL_PREFIX) :]
            if not n.isdigit() or int(n) < 1:
                raise UserError(f"--scheduler {address}: expected local:N with N worker processes (e.g. local:4).")
            # Workers get no memory limit of Dask's own: the build sizes its buckets from
            # --memory-limit, and Dask's nanny would otherwise kill a worker near its default.
            self._cluster = LocalCluster(
                n_workers=int(n),
                threads_per_worker=1,
                processes=True,
                memory_limit=0,
                dashboard_address=":0",
                silence_logs=logging.ERROR,
            )
            target = self._cluster
        else:
            target = address
        try:
            self.client = Client(target, timeout="20s")
        except (OSError, TimeoutError) as exc:
            self.close()
            raise UserError(f"--scheduler {address}: cannot reach a Dask scheduler there ({exc}).") from None
        self._token = uuid.uuid4().hex[:8]

    @property
    def dashboard_link(self) -> str | None:
        try:
            if "dashboard" not in self.client.scheduler_info().get("services", {}):
                return None
            return self.client.dashboard_link
        except Exception:
            return None

    def run(self, fn: Callable, jobs: Sequence) -> Iterator[tuple[int, object]]:
        from distributed import as_completed
        from distributed.client import FutureCancelledError
        from distributed.scheduler import KilledWorker

        name = fn.__name__.replace("_", "-")
        futures = [
            self.client.submit(fn, j, key=f"pcvr-{name}-{i}-{self._token}", pure=False, retries=0)
            for i, j in enumerate(jobs)
        ]
        index = {f.key: i for i, f in enumerate(futures)}
        try:
            for f in as_completed(futures):
                try:
                    result = f.result()
                except KilledWorker as exc:
                    raise UserError(
                        f"the Dask workers running {name} task {index[f.key]} died too often to go on ({exc})."
                    ) from None
                except FutureCancelledError:
                    raise UserError(f"the Dask cluster cancelled {name} task {index[f.key]}.") from None
                yield index[f.key], result
                f.release()
        finally:
            undone = [f for f in futures if not f.done()]
            if undone:
                self.client.cancel(undone)
                self._settle({f.key for f in undone})

    def _settle(self, keys: set[str]) -> None:
        """Wait (at most ``SETTLE_S``) until no worker still runs one of ``keys``: a cancelled task
        goes on where it runs, and the files it writes must not appear once the build has removed
        its partial output."""

        def running(dask_worker) -> int:
            return sum(1 for k, ts in dask_worker.state.tasks.items() if k in keys and ts.state in _RUNNING)

        deadline = time.monotonic() + SETTLE_S
        while time.monotonic() < deadline:
            try:
                counts = self.client.run(running, on_error="return").values()
                if not sum(c for c in counts if isinstance(c, int)):  # a dead worker runs nothing
                    return
            except Exception:  # a cluster going away runs nothing
                return
            time.sleep(0.05)

    def close(self) -> None:
        client = getattr(self, "client", None)
        if client is not None:
            client.close()
        if self._cluster is not None:
            self._cluster.close()


def open_executor(scheduler: str | None, workers: int):
    return LocalExecutor(workers) if scheduler is None else DaskExecutor(scheduler)
