"""`pcvr build`: input files -> one balanced kd-tree LoD dataset (protocol/dataset.py).

Out of core by construction: pass 1 samples the input to place the top of the tree, pass 2 spills
raw records into per-subtree buckets on disk, then each bucket (sized to fit the memory limit) is
built in memory as an independent task, two at a time. A cloud that fits the limit skips the
spill. The dataset is written under a hidden temporary name beside the target and renamed into
place only when complete.
"""

from __future__ import annotations

import errno
import functools
import os
import shutil
import socket
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

import numpy as np
import pyarrow as pa

from protocol.addresses import pid_alive
from protocol.dataset import HIERARCHY_FILE, META_FILE, POINTS_DIR, AttributeSpec, DatasetMeta
from services.runtime.errors import UserError
from services.runtime.sizes import parse_size

from . import kernels
from .assemble import TopTree, assemble, to_node_table
from .executors import open_executor
from .inputs import Inputs, open_inputs
from .phase_meter import PhaseCost, PhaseMeter
from .progress import Progress
from .remote_output import RemoteDataset, is_url
from .subtree import build_subtree
from .tasks import (
    BucketJob,
    BucketReader,
    DistributeJob,
    FileFlusher,
    InputSpec,
    TopRouting,
    build_bucket,
    distribute_block,
    forget_inputs,
    lend_inputs,
    remove_fragments,
)

DEFAULT_LEAF_SIZE = 20_000
TOP_FILE = "top.arrow"
DEFAULT_MEMORY_LIMIT = "1G"
CHUNK_POINTS = 1 << 18
#: raw buckets read ahead of their builds in a local build (each budgeted beside the builds')
READ_AHEAD = 1
#: beside the dataset being written: fragments, the input-order spill, the bucket roots' points
SPILL_DIR = "_spill"
#: what a build process holds before its first point (interpreter, numpy, pyarrow, laspy, the
#: compiled kernels), measured on the build (about 190 MB) and fixed, not read at run time: the
#: memory budget decides the buckets, so a measured figure would make two builds of the same
#: input differ, here and on a Dask cluster alike
PROCESS_BASELINE = 224 << 20
#: errors that mean the dataset's file system ran out of room (or of the user's quota), not a bug
DISK_FULL = frozenset({errno.ENOSPC, errno.EDQUOT})


@dataclass
class BuildReport:
    output: str
    points: int
    nodes: int
    depth: int
    buckets: int
    dropped_nonfinite: int
    seconds: float
    costs: dict[str, PhaseCost] = field(default_factory=dict)
    peak_rss: int = 0  # bytes: this process's high-water mark (VmHWM) at the end of the build
    peak_anon: int = 0  # bytes: the most anonymous memory (RSS less shared file pages) seen
    #: the largest bucket against the points a bucket may hold (the sample places the buckets'
    #: bounds, so a bucket can exceed its share of --memory-limit by the sample's error)
    largest_bucket_fill: float = 0.0

    @property
    def phases(self) -> dict[str, float]:
        return {k: c.seconds for k, c in self.costs.items()}

    @property
    def points_per_second(self) -> float:
        return self.points / self.seconds if self.seconds > 0 else 0.0


def _return_freed_memory_to_the_os() -> None:
    """A fixed mmap threshold: freed chunk buffers go back to the OS instead of staying in RSS.

    glibc raises its mmap threshold after every large free, so chunk-sized buffers end up on the
    heap and the process keeps their pages; for a build under --memory-limit that is the
    difference between holding the limit and not. (numpy's transparent-huge-page hint stays on:
    it is worth ~5 % of the build's CPU time, and costs at most 2 MB per large array.)
    """
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(-3, 16 << 20)  # M_MMAP_THRESHOLD
        libc.mallopt(-1, 4 << 20)  # M_TRIM_THRESHOLD
    except (OSError, AttributeError):
        pass


def peak_rss() -> int:
    """VmHWM of this process (unlike ru_maxrss it is not inherited from a forking parent)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


def build_dataset(
    inputs: list[str],
    output: str,
    *,
    leaf_size: int = DEFAULT_LEAF_SIZE,
    sample_size: int | None = None,
    memory_limit: str | int = DEFAULT_MEMORY_LIMIT,
    force: bool = False,
    attributes: tuple[str, ...] | None = None,
    strict: bool = False,
    quiet: bool = True,
    scale: float | None = None,
    workers: int = 2,
    columns: str | None = None,
    progress: Progress | None = None,
    scheduler: str | None = None,
    spill_dir: str | None = None,
) -> BuildReport:
    """Build ``inputs`` into the dataset ``output``; ``scheduler`` (a Dask scheduler address, or
    ``local:N``) runs the out-of-core tasks on a dask.distributed cluster instead of ``workers``
    threads here, with the same result byte for byte. The spill goes under ``spill_dir`` when
    given (a directory every worker reaches), else beside the dataset being written."""
    t0 = time.perf_counter()
    if leaf_size < 2:
        raise UserError(f"--leaf-size must be at least 2 (got {leaf_size}).")
    if sample_size is not None and sample_size < 1:
        raise UserError(f"--sample-size must be at least 1 (got {sample_size}).")
    sample_target = max(leaf_size // 4, 1) if sample_size is None else sample_size
    remote = RemoteDataset(output, force) if is_url(output) else None
    out = Path(output) if remote is None else PurePosixPath(remote.root)
    if remote is None:
        _remove_stale_partials(out)
        if out.exists() and not force:
            raise UserError(f"{out} already exists (use --force to replace it).")
        if not out.parent.exists():
            raise UserError(f"{out.parent} does not exist (the dataset's parent directory must exist).")
    limit = parse_size(memory_limit, "--memory-limit")
    own_spill = None if spill_dir is None else _own_spill(Path(spill_dir))
    _return_freed_memory_to_the_os()
    kernels.warm_up()  # load compiled kernels now, so the memory they take is measured
    progress = progress or Progress(enabled=False if quiet else None)
    spec = InputSpec(tuple(inputs), strict, tuple(attributes) if attributes else None, scale, columns)
    src = open_inputs(inputs, strict=strict, attributes=attributes, scale=scale, columns=columns)
    lend_inputs(spec, src)
    if remote is None:
        tmp = out.parent / f".{out.name}.partial-{os.getpid()}"
        shutil.rmtree(tmp, ignore_errors=True)
    else:  # the spill, the hierarchy and the top of the tree, uploaded once complete
        tmp = Path(tempfile.mkdtemp(prefix="pcvr-build-"))
    (tmp / POINTS_DIR).mkdir(parents=True)
    spill = own_spill or tmp / SPILL_DIR
    nodes_at = str(tmp / POINTS_DIR) if remote is None else remote.path(POINTS_DIR)
    executor = None
    meter = PhaseMeter()
    try:
        executor = open_executor(scheduler, workers)
        if executor.dashboard_link and not quiet:
            print(f"pcvr build: Dask dashboard at {executor.dashboard_link}", file=sys.stderr, flush=True)
        with meter:
            nodes, g, n_buckets, rgb_peak, fill = _build(
                src, spec, tmp, spill, nodes_at, leaf_size, sample_target, limit, workers, executor, progress, meter
            )
            meta = _meta(src, out, nodes, g, leaf_size, sample_target, limit, n_buckets, rgb_peak, meter.seconds())
            if remote is None:
                (tmp / META_FILE).write_text(meta.to_json())  # written last: a dataset is complete
                _replace(tmp, out, force)
            else:
                remote.upload(str(tmp / POINTS_DIR / TOP_FILE), f"{POINTS_DIR}/{TOP_FILE}")
                remote.upload(str(tmp / HIERARCHY_FILE), HIERARCHY_FILE)
                remote.write_meta(meta.to_json())  # last: a reader sees the dataset complete or not at all
                shutil.rmtree(tmp, ignore_errors=True)
    except BaseException as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.rmtree(spill, ignore_errors=True)
        if remote is not None:
            remote.remove()
        if isinstance(exc, OSError) and exc.errno in DISK_FULL:
            raise UserError(
                f"{out}: the disk is full ({os.strerror(exc.errno)}); the partial dataset was removed."
            ) from exc
        raise
    finally:
        progress.finish()
        if executor is not None:
            executor.close()
        forget_inputs(spec)
        src.close()
    return BuildReport(
        output=str(out),
        points=meta.point_count,
        nodes=meta.node_count,
        depth=meta.depth,
        buckets=n_buckets,
        dropped_nonfinite=src.dropped_nonfinite,
        seconds=time.perf_counter() - t0,
        costs=dict(meter.costs),
        peak_rss=peak_rss(),
        peak_anon=meter.peak,
        largest_bucket_fill=fill,
    )


def _remove_stale_partials(out: Path) -> None:
    """Trees left by builds that were killed (their pid is gone): temporary ones are removed, and
    so is the previous dataset a ``--force`` build had moved aside (``.NAME.old-PID``), unless the
    kill came between its two renames and it is the only dataset left: then it is put back."""
    for p in out.parent.glob(f".{out.name}.partial-*"):
        if _dead(p):
            shutil.rmtree(p, ignore_errors=True)
    for p in sorted(out.parent.glob(f".{out.name}.old-*")):
        if not _dead(p):
            continue
        if not out.exists() and (p / META_FILE).is_file():
            os.rename(p, out)
        elif p.is_dir():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)


def _own_spill(parent: Path) -> Path:
    """A spill directory of this build's own under ``parent``, after sweeping those this host's
    killed builds left there (another host's cannot be told dead from here, so they stay)."""
    if not parent.is_dir():
        raise UserError(f"--spill-dir {parent}: no such directory.")
    host = socket.gethostname()
    for p in parent.glob(f".pcvr-spill-{host}-*"):
        if _dead(p):
            shutil.rmtree(p, ignore_errors=True)
    spill = parent / f".pcvr-spill-{host}-{os.getpid()}"
    shutil.rmtree(spill, ignore_errors=True)
    return spill


def _dead(leftover: Path) -> bool:
    """Whether the build that named ``leftover`` after its pid has gone."""
    pid = leftover.name.rsplit("-", 1)[1]
    return not pid.isdigit() or not pid_alive(int(pid))


def _replace(tmp: Path, out: Path, force: bool) -> None:
    if out.exists():
        if not force:
            raise UserError(f"{out} already exists (use --force to replace it).")
        old = out.parent / f".{out.name}.old-{os.getpid()}"
        os.rename(out, old)
        os.rename(tmp, out)
        shutil.rmtree(old, ignore_errors=True) if old.is_dir() else old.unlink()
    else:
        os.rename(tmp, out)


def _bytes_per_point(src: Inputs) -> int:
    attr = sum(np.dtype(a.dtype).itemsize for a in src.attributes)
    # raw + gathered columns + coordinate copies + perm/order/src (int64) + owner
    return src.raw_dtype.itemsize + (12 + attr) + 12 + 3 * 8 + 4 + 16


def _build(
    src: Inputs,
    spec: InputSpec,
    tmp: Path,
    spill: Path,
    nodes_at: str,
    leaf_size: int,
    sample_target: int,
    limit: int,
    workers: int,
    executor,
    progress: Progress,
    meter: PhaseMeter,
):
    bpp = _bytes_per_point(src)
    spare = max(limit - PROCESS_BASELINE - (64 << 20), 32 << 20)
    n_est = src.point_count_estimate
    points_dir = tmp / POINTS_DIR
    if n_est >= 0 and n_est * bpp <= spare:
        with meter.phase("read"):
            progress.phase("reading", n_est)
            raw = src.read_all(progress)
        if len(raw) == 0:
            raise UserError(f"{src.describe()}: no points to build (all were empty or dropped).")
        with meter.phase("build"):
            progress.phase("building", len(raw))
            r = build_subtree(raw, src.decode, src.attributes, leaf_size, sample_target, f"{nodes_at}/b0000.arrow")
            progress.advance(len(raw))
            del raw
        results, top, fill = [r], TopTree.single(), 0.0
    else:
        ahead = 0 if executor.remote else READ_AHEAD * src.raw_dtype.itemsize
        cap = max(spare // (max(workers, 1) * bpp + ahead), 4 * leaf_size)
        # a distribute task holds its block's records once, routed; the pass holds no bucket
        block = max(spare // (2 * max(workers, 1) * src.raw_dtype.itemsize), CHUNK_POINTS)
        block = block // CHUNK_POINTS * CHUNK_POINTS
        results, top, fill = _out_of_core(
            src, spec, spill, nodes_at, leaf_size, sample_target, cap, block, executor, progress, meter
        )
    with meter.phase("assemble"):
        point_files = [f"{POINTS_DIR}/{TOP_FILE}"]
        file_index: dict[int, int] = {}
        for b, r in enumerate(results):
            if r is not None and r.file is not None:
                file_index[b] = len(point_files)
                point_files.append(f"{POINTS_DIR}/{Path(r.file).name}")
        g = assemble(top, results, src.attributes, sample_target, str(points_dir / TOP_FILE), file_index)
        g["point_files"] = point_files
        nodes = to_node_table(g, src.scale, src.offset)
        with pa.OSFile(str(tmp / HIERARCHY_FILE), "wb") as sink:
            table = nodes.to_arrow()
            with pa.ipc.new_file(sink, table.schema) as w:
                w.write_table(table)
    shutil.rmtree(spill, ignore_errors=True)
    rgb_peak = max((r.rgb_peak for r in results if r is not None), default=0)
    return nodes, g, sum(r is not None for r in results), rgb_peak, fill


def _out_of_core(
    src: Inputs,
    spec: InputSpec,
    spill_dir: Path,
    nodes_at: str,
    leaf_size: int,
    sample_target: int,
    cap: int,
    block_points: int,
    executor,
    progress: Progress,
    meter: PhaseMeter,
):
    spill_dir.mkdir()
    with meter.phase("sample"):
        sample = src.sample(progress, spill_dir)  # pass 1 (spills input order if not re-readable)
    n = src.point_count
    if n == 0:
        raise UserError(f"{src.describe()}: no points to build (all were empty or dropped).")
    top = TopTree.from_sample(sample, max(int(len(sample) * cap / max(n, 1)), 1))
    routing = top.routing()
    nb = routing.buckets
    # Pass 2: blocks of the input routed to per-bucket fragments, in parallel.
    with meter.phase("distribute"):
        progress.phase("distributing", n)
        jobs = _distribute_jobs(src, routing, str(spill_dir), block_points)
        counts = np.zeros((len(jobs), nb), np.int64)
        for k, c in executor.run(distribute_block, jobs):
            counts[k] = c
            progress.advance(jobs[k].count)
        src.remove_spill()
    # Pass 3: one subtree per bucket.
    with meter.phase("build"):
        progress.phase("building", n)
        bucket_jobs = [
            BucketJob(
                bucket=b,
                spill_dir=str(spill_dir),
                blocks=np.flatnonzero(counts[:, b]).astype(np.int32),
                counts=counts[counts[:, b] > 0, b],
                dtype=src.raw_dtype,
                inputs=spec,
                leaf_size=leaf_size,
                sample_target=sample_target,
                out_path=f"{nodes_at}/b{b:04d}.arrow",
            )
            for b in range(nb)
            if counts[:, b].any()
        ]
        # Last written, first built: the fragments the distribute pass wrote last are the ones
        # still in the page cache. The output does not depend on the order.
        bucket_jobs.sort(key=lambda j: -int(j.blocks[-1]))
        # the spill is this machine's whatever the output: a local build reads ahead (as _build
        # budgets it); only node files on this machine's disk are flushed
        reader = None if executor.remote else BucketReader(bucket_jobs, READ_AHEAD)
        flusher = None if executor.remote or is_url(nodes_at) else FileFlusher()
        results: list = [None] * nb
        try:
            task = build_bucket if executor.remote else functools.partial(build_bucket, reader=reader, flusher=flusher)
            for i, r in executor.run(task, bucket_jobs):
                job = bucket_jobs[i]
                remove_fragments(job)
                results[job.bucket] = r
                progress.advance(int(job.counts.sum()))
            if flusher is not None:
                flusher.close()
        finally:
            if reader is not None:
                reader.close()
            if flusher is not None:
                flusher.close(check=False)  # after an error: that error is the one to report
    return results, top, float(counts.sum(axis=0).max()) / cap


def _distribute_jobs(src: Inputs, routing: TopRouting, spill_dir: str, block_points: int) -> list[DistributeJob]:
    """Blocks of at most ``block_points`` records, in input order, never across two files."""
    jobs = []
    base = 0
    itemsize = src.raw_dtype.itemsize
    for path, offset, count, shift, source in src.record_ranges():
        for first in range(0, count, block_points):
            m = min(block_points, count - first)
            jobs.append(
                DistributeJob(
                    index=len(jobs),
                    path=path,
                    byte_offset=offset + first * itemsize,
                    count=m,
                    dtype=src.raw_dtype,
                    shift=shift,
                    index_base=base + first,
                    source=source,
                    routing=routing,
                    spill_dir=spill_dir,
                )
            )
        base += count
    return jobs


def _meta(
    src: Inputs, out: Path, nodes, g, leaf_size, sample_target, limit, n_buckets, rgb_peak, phases
) -> DatasetMeta:
    root_min = nodes.bbox_min[0]
    root_max = nodes.bbox_max[0]
    has_rgb = "red" in src.attribute_names
    return DatasetMeta(
        name=out.stem if out.suffix == ".pcvr" else out.name,
        point_count=int(nodes.subtree_count[0]),
        node_count=len(nodes),
        depth=int(nodes.depth.max()),
        offset=tuple(float(v) for v in src.offset),
        scale=tuple(float(v) for v in src.scale),
        bbox_min=tuple(float(v) for v in root_min),
        bbox_max=tuple(float(v) for v in root_max),
        attributes=tuple(AttributeSpec(a.name, np.dtype(a.dtype).name) for a in src.attributes),
        crs_wkt=src.crs_wkt,
        crs_geotiff_keys=src.crs_geotiff_keys,
        point_files=tuple(g["point_files"]),
        source_files=tuple(src.paths),
        source_format=src.format,
        las_point_format=src.las_point_format,
        las_version=src.las_version,
        rgb_bits=(8 if has_rgb and rgb_peak <= 255 else 16),
        build={
            "leaf_size": leaf_size,
            "sample_target": sample_target,
            "memory_limit": limit,
            "buckets": n_buckets,
            "dropped_nonfinite": src.dropped_nonfinite,
            "crs_vlrs": src.crs_vlrs,
            "extra_bytes": src.extra_bytes,
            "seconds": {k: round(v, 3) for k, v in phases.items()},
        },
    )
