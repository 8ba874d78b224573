"""Copying announced nodes from the loader's shared-memory slots to the GPU, within the per-frame
upload budget, and handing the slots back.

Why it checks a slot's generation before and after the copy: the loader may reuse a slot once it
is released or when its epoch changes, so an announcement can be late; a node rewritten while it
was being copied is evicted again rather than drawn with mixed data. Every slot an announcement
named is released with the generation it answers, so a late release cannot unpin a reuse. Room is
made by evicting nodes the newest draw list does not draw. A mix-in of
:class:`services.render.service.Render`, which holds ``pending``, ``pool``, ``pipe``, ``res``,
``models``, ``config``, ``capacity``, ``frame``, ``draw_keys``, the counters and ``to_loader``.
"""
from __future__ import annotations

import time

import numpy as np

from protocol import messages as M


class NodeUploads:
    def upload(self) -> tuple[int, int]:
        budget = int(self.config["upload_budget"])
        done = pts = 0
        released = []
        self.load_ms = []
        drawn_now = set(self.draw_keys.tolist())
        while self.pending and (done == 0 or pts + self.pending[0].count <= budget):
            m = self.pending.popleft()
            if not 0 <= m.slot < self.pool.spec.slots:
                self.log.warning("skipped a node_ready for slot %d of %d", m.slot, self.pool.spec.slots)
                continue
            released.append([m.slot, m.gen])         # the generation it answers: a late one cannot unpin a reuse
            if int(self.pool.gen[m.slot]) != m.gen:
                self.stale += 1
                continue
            try:
                key = int(M.node_keys([m.cloud], [m.node])[0])
                model = self.models[m.cloud] if 0 <= m.cloud < len(self.models) else np.eye(4)
                # the pipeline's pool was sized at start: a larger gpu_memory_points applies after a restart
                cap = min(int(self.config["gpu_memory_points"]), self.capacity)
                self.res.make_room(self.pipe, m.count, cap, drawn_now, replacing=key)
                ok = self.pipe.upload(key, m.layout, m.count, self.pool.slot(m.slot)[: m.nbytes], m.origin,
                                      model, m.depth, m.scheme)
            except (ValueError, TypeError, KeyError, IndexError, OverflowError) as exc:
                self.log.warning("skipped a malformed node_ready (cloud %s node %s): %s", m.cloud, m.node, exc)
                continue
            if not ok:
                self.refused += 1
            if ok and int(self.pool.gen[m.slot]) != m.gen:      # rewritten while we copied
                self.pipe.evict(key)
                self.res.remove(key)
                self.stale += 1
                continue
            if ok:
                self.res.add(key, m.count, m.scheme, self.frame)
                if m.requested_ts:
                    self.load_ms.append(round((time.monotonic() - m.requested_ts) * 1e3, 3))
                done += 1
                pts += m.count
        if released:
            self.send(self.to_loader, M.SlotRelease(self.loader_epoch or 0, released))
        return done, pts
