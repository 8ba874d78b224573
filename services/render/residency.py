"""Which nodes are on the GPU: the render process's one record of it, and the one place a node leaves.

Keys are ``node_keys(cloud, node)`` (cloud in the high 32 bits), the same int the renderer stores a
node under. GPU memory is bounded by ``gpu_memory_points``: before an upload that would not fit,
the least recently drawn nodes outside the current draw list are evicted. The renderer only
stores what it is given (:meth:`PointRenderer.upload`, :meth:`PointRenderer.evict`); what it
reports back is how its free memory is cut up (``pool_stats()["largest_free"]``), because the
pipeline's pool needs one contiguous range per node. lod hears the resident set (per colour
scheme) from :meth:`report_due` on, so it requests only what is missing.
"""

from __future__ import annotations

import numpy as np

from services.render.point_renderer import PointRenderer


class Residency:
    def __init__(self, renderer: PointRenderer):
        self.renderer = renderer
        self.count: dict[int, int] = {}
        self.scheme: dict[int, str] = {}
        self.last_drawn: dict[int, int] = {}
        self.points = 0
        self.changed = True
        self._reported_frame = -100

    def __len__(self) -> int:
        return len(self.count)

    def add(self, key: int, count: int, scheme: str, frame: int) -> None:
        """Record a node the renderer accepted (a re-upload replaces its count and scheme)."""
        self.points += count - self.count.get(key, 0)
        self.count[key] = count
        self.scheme[key] = scheme
        self.last_drawn[key] = frame
        self.changed = True

    def evict(self, key: int) -> None:
        """Take a node off the GPU (an unknown key costs the renderer a look-up)."""
        self.renderer.evict(key)
        if key in self.count:
            self.points -= self.count.pop(key)
            self.scheme.pop(key, None)
            self.last_drawn.pop(key, None)
            self.changed = True

    def make_room(self, incoming: int, capacity: int, keep: set, replacing: int | None = None) -> int:
        """Evict least recently drawn nodes not in ``keep`` until ``incoming`` points fit: in the
        point total, and in one free range of the renderer's memory. ``replacing``: the key being
        uploaded again; its own points leave the total when the upload replaces it. Returns how
        many nodes were evicted."""
        own = self.count.get(replacing, 0) if replacing is not None else 0

        def contiguous() -> bool:
            largest = self.renderer.pool_stats()["largest_free"]
            # a same-count re-upload of a resident key goes back into its own range
            return largest is None or largest >= incoming or (own and own >= incoming)

        if self.points - own + incoming <= capacity and contiguous():
            return 0
        evicted = 0
        for key in sorted(self.count, key=self.last_drawn.__getitem__):
            if self.points - own + incoming <= capacity and contiguous():
                break
            if key in keep or key == replacing:
                continue
            self.evict(key)
            evicted += 1
        return evicted

    def drawable(
        self, keys: np.ndarray, sizes: np.ndarray, frame: int, counts: np.ndarray | None = None
    ) -> tuple[list, list, list | None]:
        """The resident part of a draw list, in its order (keys, sizes, and the points to draw of
        each when ``counts`` is given); those nodes count as drawn at ``frame``."""
        out_k, out_s = [], []
        out_c = [] if counts is not None else None
        per = counts.tolist() if counts is not None else [0] * len(keys)
        for k, s, n in zip(keys.tolist(), sizes.tolist(), per):
            if k in self.count:
                out_k.append(k)
                out_s.append(s)
                if out_c is not None:
                    out_c.append(n)
                self.last_drawn[k] = frame
        return out_k, out_s, out_c

    def keys_in(self, scheme: str) -> np.ndarray:
        return np.array([k for k, s in self.scheme.items() if s == scheme], np.uint64)

    def keys_not_in(self, scheme: str) -> np.ndarray:
        return np.array([k for k, s in self.scheme.items() if s != scheme], np.uint64)

    def keys_of_cloud(self, cloud: int) -> list[int]:
        return [k for k in self.count if (k >> 32) == cloud]

    def report_due(self, frame: int) -> bool:
        """Whether lod should hear the resident set at ``frame``: 3 frames after the last report
        when it changed (a burst of uploads is one message), else every 30 (a restarted lod
        learns it)."""
        since = frame - self._reported_frame
        return (self.changed and since >= 3) or since >= 30

    def reported(self, frame: int) -> None:
        self.changed = False
        self._reported_frame = frame
