"""`pcvr bench remote`: node load latency and MB/s from local disk, S3 and HTTP, cold and warm.

One real scan (data/vol_total.laz by default, built once into bench/cache/) is read node by node
with the columns of the rgb colour scheme (X, Y, Z, red, green, blue), as the loader reads it:

* **local**: the dataset directory (``os.pread`` of the node's ranges), beside **local mmap**, the
  reader this one replaced (the points file memory-mapped, the record batch read zero-copy from
  the mapping): what reading by range costs on local disk, both on a warm page cache;
* **s3**: the dataset uploaded to moto's S3 in server mode on loopback (``s3fs``);
* **http**: the dataset under a Range-honouring HTTP/1.1 server on loopback (stdlib).

For each remote source a **cold** pass (an empty block cache: every range crosses the wire) and a
**warm** one (a second open on the same cache: every block from local disk). Per node: the wall
time of one ``Dataset.read_node`` plus touching its columns (p50/p95 in ms), and MB/s = column
bytes delivered / total time, one reader; then MB/s with the loader's 4 fetch threads, cold. The
servers are the test suite's (tests/storage_servers.py: needs the test extras, moto[server]); both
are Python servers on the same two cores, so remote figures here are upper bounds of the client's
cost, not of a real object store's latency.

Measures only; figures go into bench/RESULTS.md by hand.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
COLUMNS = ("X", "Y", "Z", "red", "green", "blue")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--scan",
        default=str(ROOT / "data" / "vol_total.laz"),
        help="the scan read node by node (built once into bench/cache/)",
    )
    p.add_argument("--rounds", type=int, default=3, help="rounds of the local passes (best round's figures kept)")


def _touch(batch) -> int:
    """Bytes of the batch's columns, each read through once (a mapped page is faulted in)."""
    n = 0
    for col in batch.columns:
        a = col.to_numpy(zero_copy_only=False)
        a.sum()
        n += a.nbytes
    return n


def _pass(read, nodes) -> dict:
    """Per-node latency and MB/s of ``read(node)`` over ``nodes`` in order, one reader."""
    times, nbytes = [], 0
    t0 = time.perf_counter()
    for node in nodes:
        t = time.perf_counter()
        nbytes += _touch(read(node))
        times.append(time.perf_counter() - t)
    total = time.perf_counter() - t0
    return {
        "p50_ms": statistics.median(times) * 1e3,
        "p95_ms": float(np.percentile(times, 95)) * 1e3,
        "mb_s": nbytes / 2**20 / total,
        "nodes": len(nodes),
    }


def _threaded(read, nodes, threads: int = 4) -> float:
    t0 = time.perf_counter()
    with ThreadPoolExecutor(threads) as pool:
        nbytes = sum(pool.map(lambda n: _touch(read(n)), nodes))
    return nbytes / 2**20 / (time.perf_counter() - t0)


def _mmap_reader(path: Path):
    """The reader this one replaced: each points file memory-mapped, a node's record batch read
    zero-copy from the mapping, then its columns selected."""
    import pyarrow as pa

    from protocol.dataset import open_dataset

    ds = open_dataset(path)
    maps = [pa.memory_map(str(path / f)) for f in ds.meta.point_files]
    schema = ds.schema
    blocks = [f.blocks for f in ds._files]

    def read(node: int):
        fi, bi = int(ds.nodes.file[node]), int(ds.nodes.batch[node])
        start, end = (int(v) for v in blocks[fi][bi])
        message = pa.ipc.read_message(maps[fi].read_at(end - start, start))
        return pa.ipc.read_record_batch(message, schema).select(list(COLUMNS))

    return read


def _best(rounds: int, fn) -> dict:
    return min((fn() for _ in range(rounds)), key=lambda r: r["p50_ms"])


def main(args: argparse.Namespace) -> int:
    sys.path.insert(0, str(ROOT))  # the loopback servers of the test suite
    from bench.render_scenes import cached_dataset
    from protocol.block_cache import BlockCache
    from protocol.dataset import open_dataset
    from tests.storage_servers import MotoS3, RangeHTTPServer

    local = cached_dataset(Path(args.scan), quiet=True)
    path = local.path
    nodes = list(range(len(local.nodes)))
    rows: list[tuple[str, str, dict, dict]] = []
    tmp = Path(tempfile.mkdtemp(prefix="pcvr-bench-remote-"))

    def local_read(n):
        return local.read_node(n, COLUMNS)

    mmap_read = _mmap_reader(path)
    for read in (local_read, mmap_read):  # the page cache warm for both
        _pass(read, nodes)
    rows.append(("local", "pread", _best(args.rounds, lambda: _pass(local_read, nodes)), {}))
    rows.append(("local", "mmap (before)", _best(args.rounds, lambda: _pass(mmap_read, nodes)), {}))
    xyz_pread = _best(args.rounds, lambda: _pass(lambda n: local.read_node(n, COLUMNS[:3]), nodes))
    xyz_mmap = _best(args.rounds, lambda: _pass(lambda n: mmap_read(n).select([0, 1, 2]), nodes))

    http_root = tmp / "http"
    http_root.mkdir()
    http = RangeHTTPServer(http_root)
    s3 = MotoS3()
    import os

    os.environ.update(s3.environment())
    urls = {"http": (http, http.upload(path, "ds.pcvr")), "s3": (s3, s3.upload(path, "ds.pcvr"))}
    threaded = {}
    for name, (server, url) in urls.items():
        cache = BlockCache(tmp / f"cache-{name}", 4 << 30)
        server.reset()
        with open_dataset(url, cache) as ds:
            opened = server.bytes_served
            cold = _pass(lambda n, ds=ds: ds.read_node(n, COLUMNS), nodes)
            cold["wire_mb"] = (server.bytes_served - opened) / 2**20
            cold["open_kb"] = opened / 1024
        server.reset()
        with open_dataset(url, cache) as ds:
            opened = server.bytes_served
            warm = _pass(lambda n, ds=ds: ds.read_node(n, COLUMNS), nodes)
            warm["wire_mb"] = (server.bytes_served - opened) / 2**20
            warm["open_kb"] = opened / 1024
        rows.append((name, "cold", cold, {}))
        rows.append((name, "warm", warm, {}))
        with open_dataset(url, BlockCache(tmp / f"cache-{name}-threads", 4 << 30)) as ds:
            threaded[name] = _threaded(lambda n, ds=ds: ds.read_node(n, COLUMNS), nodes)
    threaded["local"] = _threaded(local_read, nodes)
    http.stop()
    s3.stop()

    whole = sum((path / f).stat().st_size for f in local.meta.point_files) / 2**20
    print(f"{Path(args.scan).name}: {len(nodes)} nodes, points files {whole:.1f} MB; columns {', '.join(COLUMNS)}")
    print(f"{'source':8} {'pass':14} {'p50 ms':>8} {'p95 ms':>8} {'MB/s':>8} {'wire MB':>8} {'open kB':>8}")
    for src, kind, r, _ in rows:
        wire = f"{r['wire_mb']:8.2f}" if "wire_mb" in r else f"{'-':>8}"
        opened = f"{r['open_kb']:8.1f}" if "open_kb" in r else f"{'-':>8}"
        print(f"{src:8} {kind:14} {r['p50_ms']:8.3f} {r['p95_ms']:8.3f} {r['mb_s']:8.1f} {wire} {opened}")
    print("4 threads, cold: " + ", ".join(f"{k} {v:.1f} MB/s" for k, v in threaded.items()))
    print("\n== headline ==")
    print(
        f"node XYZ read, local: pread {xyz_pread['p50_ms'] * 1e3:.0f} us vs mmap {xyz_mmap['p50_ms'] * 1e3:.0f} us "
        f"(p50; x{xyz_pread['p50_ms'] / xyz_mmap['p50_ms']:.2f}); rgb scheme: "
        f"pread {rows[0][2]['p50_ms'] * 1e3:.0f} us vs mmap {rows[1][2]['p50_ms'] * 1e3:.0f} us"
    )
    for src in ("http", "s3"):
        cold = next(r for s, k, r, _ in rows if s == src and k == "cold")
        warm = next(r for s, k, r, _ in rows if s == src and k == "warm")
        print(
            f"{src}: cold p50 {cold['p50_ms']:.2f} ms / p95 {cold['p95_ms']:.2f} ms, {cold['mb_s']:.1f} MB/s, "
            f"{cold['wire_mb']:.2f} MB on the wire of {whole:.1f} MB of points files; "
            f"warm p50 {warm['p50_ms']:.2f} ms, {warm['mb_s']:.1f} MB/s, {warm['wire_mb']:.2f} MB on the wire"
        )
    return 0
