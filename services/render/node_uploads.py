"""Nodes the loader announced, copied from its shared-memory slots to the GPU within the per-frame
upload budget; every slot an announcement named is handed back.

Why it checks a slot's generation before and after the copy: the loader may reuse a slot once it
is released or when its epoch changes, so an announcement can be late; a node rewritten while it
was being copied is evicted again rather than drawn with mixed data. Every slot is released with
the generation it answers, so a late release cannot unpin a reuse. Announcements of an earlier
loader (another epoch) are dropped: their slots belong to a pool that was rewritten. Room is made
by evicting nodes the newest draw list does not draw.
"""

from __future__ import annotations

import logging
import time
from collections import deque

import numpy as np

from protocol import messages as M
from protocol.shm import Pool
from services.render.cloud_models import CloudModels
from services.render.point_renderer import PointRenderer
from services.render.residency import Residency


class NodeUploader:
    def __init__(
        self,
        pool: Pool,
        renderer: PointRenderer,
        residency: Residency,
        clouds: CloudModels,
        capacity: int,
        log: logging.Logger,
    ):
        self.pool = pool
        self.renderer = renderer
        self.residency = residency
        self.clouds = clouds
        self.capacity = capacity  # the renderer's memory, sized at start
        self.log = log
        self.pending: deque = deque()  # announcements not uploaded yet, oldest first
        self.loader_epoch = None
        self.stale = 0  # announcements whose slot was reused before or while we copied
        self.refused = 0  # uploads the renderer refused (no free range large enough)
        self.load_ms: list[float] = []  # request -> uploaded, for each node of the last upload()

    def announced(self, msg: M.NodeReady) -> None:
        if self.loader_epoch is None:
            self.loader_epoch = msg.epoch
        if msg.epoch == self.loader_epoch:
            self.pending.append(msg)

    def loader_started(self, epoch) -> None:
        if epoch != self.loader_epoch:
            self.log.info("loader epoch %s: dropping %d stale announcements", epoch, len(self.pending))
            self.loader_epoch = epoch
            self.pending.clear()

    def upload(self, budget: int, gpu_memory_points: int, drawn: np.ndarray, frame: int) -> tuple[int, int, list]:
        """Upload pending nodes, at least one and then up to ``budget`` points. Returns the nodes
        and points uploaded and the ``[slot, generation]`` pairs to release to the loader."""
        done = pts = 0
        released = []
        self.load_ms = []
        drawn_now = set(drawn.tolist())
        # the renderer's memory was sized at start: a larger gpu_memory_points applies after a restart
        cap = min(gpu_memory_points, self.capacity)
        while self.pending and (done == 0 or pts + self.pending[0].count <= budget):
            m = self.pending.popleft()
            if not 0 <= m.slot < self.pool.spec.slots:
                self.log.warning("skipped a node_ready for slot %d of %d", m.slot, self.pool.spec.slots)
                continue
            released.append([m.slot, m.gen])  # the generation it answers: a late one cannot unpin a reuse
            if int(self.pool.gen[m.slot]) != m.gen:
                self.stale += 1
                continue
            try:
                key = int(M.node_keys([m.cloud], [m.node])[0])
                self.residency.make_room(m.count, cap, drawn_now, replacing=key)
                ok = self.renderer.upload(
                    key,
                    m.layout,
                    m.count,
                    self.pool.slot(m.slot)[: m.nbytes],
                    m.origin,
                    self.clouds.model(m.cloud),
                    m.depth,
                    m.scheme,
                )
            except (ValueError, TypeError, KeyError, IndexError, OverflowError) as exc:
                self.log.warning("skipped a malformed node_ready (cloud %s node %s): %s", m.cloud, m.node, exc)
                continue
            if not ok:
                self.refused += 1
                continue
            if int(self.pool.gen[m.slot]) != m.gen:  # rewritten while we copied
                self.residency.evict(key)
                self.stale += 1
                continue
            self.residency.add(key, m.count, m.scheme, frame)
            if m.requested_ts:
                self.load_ms.append(round((time.monotonic() - m.requested_ts) * 1e3, 3))
            done += 1
            pts += m.count
        return done, pts, released
