"""The loader service: node requests in, shared-memory slots out; point data never on a socket.

Loop: drain ``loader_in`` (the newest ``load_request`` *replaces* the queue, so nodes lod no longer
wants are dropped unread; ``slot_release`` from render turns pinned slots into cached ones), then
load the next queued node: read only the columns the colour scheme needs (Arrow, memory-mapped,
zero-copy), convert the quantized integers to float32 relative to the node's bounding-box centre
(float64 arithmetic, so UTM-scale coordinates keep millimetres), pack the attribute, write both
into a slot and push ``node_ready(slot, node, count, layout, origin)`` to render. The loader checks
its sockets between nodes, so a new request pre-empts a stale queue within one node's read.

A node already in a cached slot is announced again without a read (render evicted it and lod asks
again). When every slot is pinned (render is behind), loading waits; it never overwrites a slot
render has not copied.

A node that does not read (its points file truncated or corrupted, before or during the run) is
logged once, listed in the heartbeat counters (``bad_nodes``, ``bad``, ``bad_why``: `pcvr api
status`) and never read again: the loader tells lod (``nodes_unreadable``, relayed by render) when
the read fails and whenever a request still names the node (a restarted lod asks again), and
drops it from the queue without a read or a log line. Lod then selects below it, so a damaged
node costs only its own points, not its subtree's (its children are often in a healthy file).
"""

from __future__ import annotations

import os
import time
from collections import deque

import numpy as np
import zmq

from protocol import messages as M
from protocol.dataset import COORDINATE_COLUMNS, open_dataset
from protocol.point_layout import SCHEME_LAYOUT, SlotLayout, columns_for_scheme, pack_attribute
from protocol.shm import Pool, PoolSpec
from services.loader.fetcher import NodeFetcher
from services.loader.shm_pool import CACHED, SlotTable
from services.runtime.service import Service, service_main
from services.runtime.transport import receive

RE_ANNOUNCE_AFTER_S = 0.5  # a node released this long ago and requested again was evicted by render
BAD_LISTED = 100  # bad nodes named in the heartbeat counters (all are counted)
TELL_AGAIN_S = 1.0  # a bad node still requested is named to lod again at most this often


def scheme_layout(scheme: str, attribute_names) -> tuple[tuple[str, ...], str]:
    """(columns to read, slot layout) of ``scheme`` on a dataset with these attribute columns.

    The scheme's layout when the dataset has its columns; else ``none`` (positions only: render
    colours by position, or falls back when the attribute is missing). Schemes that need no
    column (elevation, level) are ``none`` either way. KeyError for an unknown scheme."""
    cols = columns_for_scheme(scheme, tuple(attribute_names))
    return cols, (SCHEME_LAYOUT[scheme] if cols else "none")


def read_columns(ds, node: int, scheme: str):
    """The record batch of ``node`` with the columns ``scheme`` needs (a remote dataset's on a fetch thread)."""
    cols, _ = scheme_layout(scheme, ds.meta.attribute_names)
    return ds.read_node(node, COORDINATE_COLUMNS + tuple(cols))


def write_node(ds, node: int, scheme: str, buf: memoryview, batch=None) -> tuple[int, str, list[float], float]:
    """Read one node (or take its fetched ``batch``) into ``buf`` in the GPU layout; returns
    (count, layout, origin, read_ms)."""
    t0 = time.perf_counter()
    cols, layout = scheme_layout(scheme, ds.meta.attribute_names)
    if batch is None:
        batch = read_columns(ds, node, scheme)
    count = batch.num_rows
    lo, hi = ds.nodes.bbox_min[node], ds.nodes.bbox_max[node]
    origin = (lo + hi) * 0.5
    sl = SlotLayout(layout, count)
    if sl.nbytes > len(buf):
        raise ValueError(f"node {node} needs {sl.nbytes} bytes, slots hold {len(buf)}")
    pos, attr = sl.views(buf)
    scale, offset = ds.scale, ds.offset
    for axis, name in enumerate(COORDINATE_COLUMNS):
        ints = batch.column(name).to_numpy(zero_copy_only=False)
        # (int * scale + offset) - origin in float64, then float32: exact to well under a mm
        pos[:, axis] = ints * scale[axis] + (offset[axis] - origin[axis])
    if attr is not None:
        packed = pack_attribute(
            layout, {c: batch.column(c).to_numpy(zero_copy_only=False) for c in cols}, rgb_bits=ds.meta.rgb_bits
        )
        attr[...] = packed
    return count, layout, [float(v) for v in origin], (time.perf_counter() - t0) * 1e3


class Loader(Service):
    name = "loader"
    fetcher: NodeFetcher | None = None  # fetch threads, when a dataset is remote

    def __init__(self, run_dir: str):
        super().__init__(run_dir)
        self.datasets = [open_dataset(p) for p in self.info.datasets]
        self.spec = PoolSpec.from_dict(self.info.pool)
        self.pool = Pool.attach(self.spec)
        self.table = SlotTable(self.spec.slots)
        self.epoch = os.getpid()
        self.inbox = self.socket(zmq.PULL, bind="loader_in", hwm=1000)
        self.out = self.socket(zmq.PUSH, connect="render_in", hwm=10000)
        self.slot_meta: dict[int, tuple] = {}
        self.first_seen: dict[tuple, float] = {}
        self.queue: deque = deque()
        self.queue_scheme = "rgb"
        self.request_ts = 0.0
        self.bad: dict[tuple[int, int], str] = {}  # (cloud, node) -> why it does not read
        self.told: dict[tuple[int, int], float] = {}  # bad node -> when lod was last told
        self.fetcher = NodeFetcher(self.log) if any(ds.remote for ds in self.datasets) else None
        self.stats = {
            "nodes": 0,
            "bytes": 0,
            "busy_s": 0.0,
            "reannounced": 0,
            "dropped": 0,
            "requests": 0,
            "last_request_to_ready_ms": 0.0,
            "stale_releases": 0,
            "bad_requested": 0,  # load requests that named a node known not to read
        }
        self.log.info(
            "attached pool %s: %d slots of %d KiB (%.0f MiB), %d cloud(s)",
            self.spec.name,
            self.spec.slots,
            self.spec.slot_bytes // 1024,
            self.spec.nbytes / 2**20,
            len(self.datasets),
        )
        for cloud, ds in enumerate(self.datasets):
            if ds.remote:
                cache = ds.store.cache
                self.log.info(
                    "cloud %d: %s, nodes fetched by byte range on %d threads, cached in %s (%.0f MiB bound)",
                    cloud,
                    ds.location,
                    self.fetcher.workers,
                    cache.root if cache is not None else "nothing",
                    (cache.max_bytes if cache is not None else 0) / 2**20,
                )
            for why in ds.damaged.values():
                self.log.warning("cloud %d: %s", cloud, why)
            nodes = ds.damaged_nodes()
            for node in nodes.tolist():
                self.bad[(cloud, node)] = ds.damaged[int(ds.nodes.file[node])]
            if len(nodes):
                self.log.warning("cloud %d: %d node(s) in damaged files will not be read", cloud, len(nodes))
        self.send(self.out, M.LoaderHello(self.epoch, self.spec.slots, self.spec.slot_bytes))

    def handle_inbox(self) -> None:
        for env, msg in receive(self.inbox, self.log):
            if isinstance(msg, M.LoadRequest):
                self.on_load_request(env, msg)
            elif isinstance(msg, M.SlotRelease):
                if msg.epoch == self.epoch:
                    self.on_slot_release(env, msg)
            elif isinstance(msg, M.RenderHello):
                n = self.table.release_all()
                self.log.info("render %s (re)started: %d pinned slots released", msg.instance, n)
                self.send(self.out, M.LoaderHello(self.epoch, self.spec.slots, self.spec.slot_bytes))

    def on_slot_release(self, env, msg: M.SlotRelease) -> None:
        """Unpin each ``[slot, gen]`` whose generation is still the slot's: a late release of a slot
        the loader has since written again (another node, pinned for its own announcement) is ignored."""
        now = time.monotonic()
        bad = 0
        for item in msg.slots:
            try:
                slot, gen = (int(v) for v in item)
            except (TypeError, ValueError):
                bad += 1
                continue
            if not 0 <= slot < self.spec.slots:
                bad += 1
            elif int(self.pool.gen[slot]) == gen:
                self.table.release(slot, now)
            else:
                self.stats["stale_releases"] += 1
        if bad:
            self.log.warning(
                "skipped %d malformed entr%s of a slot_release from %s (not [slot, gen])",
                bad,
                "y" if bad == 1 else "ies",
                env.sender or "?",
            )

    def on_load_request(self, env, msg: M.LoadRequest) -> None:
        """The newest request replaces the queue; ``dropped`` counts the queued nodes it no longer wants."""
        if msg.scheme not in SCHEME_LAYOUT:
            self.log.warning("skipped a load_request from %s: unknown colour scheme %r", env.sender or "?", msg.scheme)
            return
        clouds, nodes = msg.clouds, msg.nodes
        if len(clouds) != len(nodes):
            self.log.warning(
                "skipped a load_request from %s: %d clouds for %d nodes", env.sender or "?", len(clouds), len(nodes)
            )
            return
        old = set(self.queue)
        self.queue = deque(zip(clouds.tolist(), nodes.tolist()))
        # lod repeats its request every half second: a node still wanted is not dropped
        self.stats["dropped"] += len(old.difference(self.queue))
        # when each wanted node was first asked for (request -> ready latency)
        self.first_seen = {k: self.first_seen.get(k, env.ts) for k in self.queue}
        self.queue_scheme, self.request_ts = msg.scheme, env.ts
        self.stats["requests"] += 1
        if self.bad:
            named = [k for k in self.queue if k in self.bad]
            if named:
                self.stats["bad_requested"] += 1
                self.tell_unreadable(named)
        if self.fetcher is not None:
            self.fetcher.forget({self._fetch_key(c, n) for c, n in self.queue})

    def tell_unreadable(self, keys: list[tuple[int, int]]) -> None:
        """Name these bad nodes to lod (through render), each at most once per ``TELL_AGAIN_S``."""
        now = time.monotonic()
        keys = [k for k in keys if now - self.told.get(k, -1e9) >= TELL_AGAIN_S]
        if keys:
            self.told.update(dict.fromkeys(keys, now))
            clouds, nodes = zip(*keys)
            self.send(self.out, M.NodesUnreadable(np.array(clouds, np.int32), np.array(nodes, np.int32)))

    def _fetch_key(self, cloud: int, node: int) -> tuple:
        return (cloud, node, self.queue_scheme)

    def pump_fetches(self) -> None:
        """Take what the fetch threads read; start the next queued remote nodes not resident."""
        if self.fetcher is None:
            return
        self.fetcher.harvest()
        for cloud, node in list(self.queue)[: 4 * self.fetcher.in_flight]:
            if self.fetcher.busy() >= self.fetcher.in_flight:
                break
            if not (0 <= cloud < len(self.datasets)) or (cloud, node) in self.bad:
                continue
            ds = self.datasets[cloud]
            if not ds.remote or not 0 <= node < len(ds.nodes):
                continue
            scheme = self.queue_scheme
            _, layout = scheme_layout(scheme, ds.meta.attribute_names)
            if self.table.lookup((cloud, node, layout)) is not None:
                continue
            self.fetcher.want(
                self._fetch_key(cloud, node), lambda ds=ds, node=node, s=scheme: read_columns(ds, node, s)
            )

    def load_next(self) -> bool:
        """Load (or re-announce) the next queued node; False when nothing could be done. A remote
        node not fetched yet is passed over (its fetch runs): the nodes behind it go on loading."""
        i = 0
        while i < len(self.queue):
            cloud, node = self.queue[i]
            if (
                not (0 <= cloud < len(self.datasets))
                or not (0 <= node < len(self.datasets[cloud].nodes))
                or (cloud, node) in self.bad
            ):
                del self.queue[i]
                continue
            scheme = self.queue_scheme
            ds = self.datasets[cloud]
            _, layout = scheme_layout(scheme, ds.meta.attribute_names)
            key = (cloud, node, layout)
            slot = self.table.lookup(key)
            if slot is not None:
                del self.queue[i]
                st = self.table.state[slot]
                if st == CACHED and time.monotonic() - self.table.released_at[slot] > RE_ANNOUNCE_AFTER_S:
                    self.table.pin(slot, key)
                    self._announce(slot, cloud, node, layout, scheme)
                    self.stats["reannounced"] += 1
                    return True
                continue  # pinned (render has not copied it yet) or just released
            batch = None
            if ds.remote and self.fetcher is not None:
                try:
                    batch = self.fetcher.take(self._fetch_key(cloud, node))
                except Exception as exc:  # the object is gone, access denied: a node that does not read
                    del self.queue[i]
                    self._mark_bad(cloud, node, exc)
                    continue
                if batch is None:
                    i += 1
                    continue
            slot = self.table.acquire()
            if slot is None:
                if batch is not None:
                    self.fetcher.ready[self._fetch_key(cloud, node)] = batch  # kept for when a slot frees
                return False  # every slot pinned: wait for render
            del self.queue[i]
            t0 = time.perf_counter()
            self.pool.gen[slot] += np.uint64(1)  # before writing: render detects a reuse under it
            try:
                count, layout, origin, read_ms = write_node(ds, node, scheme, self.pool.slot(slot), batch)
            except Exception as exc:  # a broken node must not stop the loader
                self._mark_bad(cloud, node, exc)
                self.table.give_back(slot)
                continue
            self.table.pin(slot, (cloud, node, layout))
            self.slot_meta[slot] = (count, origin, read_ms)
            nbytes = SlotLayout(layout, count).nbytes
            self.stats["nodes"] += 1
            self.stats["bytes"] += nbytes
            self.stats["busy_s"] += time.perf_counter() - t0
            self._announce(slot, cloud, node, layout, scheme)
            return True
        return False

    def _mark_bad(self, cloud: int, node: int, exc: Exception) -> None:
        self.bad[(cloud, node)] = str(exc)
        self.log.warning("cloud %d node %d does not read, and will not be read again: %s", cloud, node, exc)
        self.tell_unreadable([(cloud, node)])

    def _announce(self, slot, cloud, node, layout, scheme) -> None:
        count, origin, read_ms = self.slot_meta[slot]
        ds = self.datasets[cloud]
        msg = M.NodeReady(
            self.epoch,
            slot,
            cloud,
            node,
            count,
            layout,
            scheme,
            origin,
            int(ds.nodes.depth[node]),
            SlotLayout(layout, count).nbytes,
            self.first_seen.pop((cloud, node), self.request_ts),
            read_ms,
            int(self.pool.gen[slot]),
        )
        if not self.send(self.out, msg):
            self.table.release(slot)  # render not there: keep the bytes cached
        self.stats["last_request_to_ready_ms"] = (time.monotonic() - msg.requested_ts) * 1e3

    def state_line(self) -> str:
        c = self.table.counts()
        mbs = self.stats["bytes"] / 2**20 / self.stats["busy_s"] if self.stats["busy_s"] else 0.0
        what = f"loading, {len(self.queue)} queued" if self.queue else "idle"
        return (
            f"{what}; slots {c['pinned']} pinned / {c['cached']} cached / {c['free']} free; "
            f"{self.stats['nodes']} nodes read at {mbs:.0f} MB/s"
        )

    def counters(self) -> dict:
        c = dict(self.stats)
        c.update(self.table.counts())
        c["queue"] = len(self.queue)
        c["bad_nodes"] = len(self.bad)
        c["bad"] = [f"{cloud}:{node}" for cloud, node in list(self.bad)[:BAD_LISTED]]
        c["bad_why"] = sorted(set(self.bad.values()))[:10]
        c["mb_per_s"] = self.stats["bytes"] / 2**20 / self.stats["busy_s"] if self.stats["busy_s"] else 0.0
        if self.fetcher is not None:
            c.update(self.fetcher.stats)
            c["fetching"] = len(self.fetcher.running)
            for k in ("requests", "bytes_fetched", "cache_hits", "cache_bytes"):
                c[f"remote_{k}"] = sum(ds.transfer_stats.get(k, 0) for ds in self.datasets)
        return c

    def run(self) -> None:
        poller = zmq.Poller()
        poller.register(self.inbox, zmq.POLLIN)
        poller.register(self.control, zmq.POLLIN)
        last_state = ""
        while not self.stopping:
            self.poll_control()
            self.handle_inbox()
            self.pump_fetches()
            busy_until = time.monotonic() + 0.02
            worked = False
            while time.monotonic() < busy_until and self.load_next():
                worked = True
            line = self.state_line()
            if line.split(";")[0] != last_state:
                last_state = line.split(";")[0]
                self.log.info("%s", line)
            self.beat(lambda line=line: (line, self.counters()))
            if not worked:  # fetches running: look again soon for what they brought
                poller.poll(10 if self.fetcher is not None and self.fetcher.running else 50)


if __name__ == "__main__":
    raise SystemExit(service_main(Loader))
