"""Where each resident node's points are on the GPU: the point pool buffers and the per-node table
the frame assembly gathers from.

Positions (float32 xyz relative to the node origin) and one 32-bit attribute word per point live
in two big buffers; a node is a range in both (:mod:`pool`). The attribute word holds whatever
the active colour scheme's layout packs (rgba8, a class byte, a 16-bit intensity, return and
count bytes), so switching schemes re-uploads only that word: :meth:`NodeStore.upload` for a
resident key with the same count rewrites the attribute range and keeps the positions.

The node table is a set of numpy columns indexed by row, plus sorted key arrays for a vectorised
key -> row lookup (``searchsorted``), so a frame never loops over nodes in Python.

Which nodes are resident is not decided here: the render service's ``Residency`` uploads and
evicts, and reads the free ranges back through ``PointPipeline.pool_stats``.
"""

from __future__ import annotations

import moderngl
import numpy as np

from protocol.point_layout import SlotLayout

from .colors import LAYOUT_CODE
from .pool import RangeAllocator

MAX_CLOUDS = 64
DENSE_KEYS = 1 << 22


def attribute_words(layout: str, attr: np.ndarray | None, count: int) -> np.ndarray:
    """The packed attribute as one uint32 per point (what the vertex shader reads as ``uint``)."""
    if attr is None:
        return np.zeros(count, dtype=np.uint32)
    if layout == "rgba8":
        return np.ascontiguousarray(attr, dtype=np.uint8).reshape(count, 4).view("<u4").reshape(count)
    if layout == "u8x2":
        return np.ascontiguousarray(attr, dtype=np.uint8).reshape(count, 2).view("<u2").reshape(count).astype(np.uint32)
    return np.asarray(attr).astype(np.uint32)


class NodeStore:
    def __init__(self, ctx: moderngl.Context, capacity_points: int, max_nodes: int = 1 << 16):
        self.ctx = ctx
        self.alloc = RangeAllocator(capacity_points)
        self.positions = ctx.buffer(reserve=capacity_points * 12)
        self.attributes = ctx.buffer(reserve=capacity_points * 4)
        self._rows: dict[int, int] = {}
        self._free_rows: list[int] = []
        n = max_nodes
        self.start = np.zeros(n, np.uint32)
        self.count = np.zeros(n, np.uint32)
        # everything a frame reads per row in one float64 record, so a frame does one gather.
        # Columns (RECORD_*): origin xyz in the cloud frame, world elevation of the origin,
        # level, cloud (model matrix index), layout code, count, first point; counts and offsets
        # < 2**53 are exact.
        self.record = np.zeros((n, 9), np.float64)
        self.models: list[np.ndarray] = []  # per cloud model matrix (float64)
        self._model_ids: dict[bytes, int] = {}
        self.z_range = np.array([np.inf, -np.inf])  # world elevation of resident points
        self._sorted_keys = np.zeros(0, np.int64)
        self._sorted_rows = np.zeros(0, np.int64)
        self._dense = np.full(1024, -1, np.int32)  # key -> row for small non-negative keys
        self._dirty = True

    # -- bookkeeping -------------------------------------------------------------------------
    def resident(self) -> set[int]:
        return set(self._rows)

    @property
    def nodes(self) -> int:
        return len(self._rows)

    def _cloud_id(self, model: np.ndarray) -> int:
        m = np.asarray(model, np.float64).reshape(4, 4)
        k = m.tobytes()
        cid = self._model_ids.get(k)
        if cid is None:
            if len(self.models) >= MAX_CLOUDS:
                raise ValueError(f"at most {MAX_CLOUDS} distinct cloud model matrices are supported.")
            cid = self._model_ids[k] = len(self.models)
            self.models.append(m)
        return cid

    def rows_of(self, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rows of ``keys`` and a mask of which keys are resident (vectorised).

        Node ids below DENSE_KEYS go through a dense key -> row array (one gather); others through
        a sorted key array and searchsorted.
        """
        if len(keys) and keys.min() >= 0 and keys.max() < len(self._dense):
            rows = self._dense[keys]
            return rows, rows >= 0
        if self._dirty:
            ks = np.fromiter(self._rows.keys(), np.int64, len(self._rows))
            rs = np.fromiter(self._rows.values(), np.int64, len(self._rows))
            order = np.argsort(ks, kind="stable")
            self._sorted_keys, self._sorted_rows = ks[order], rs[order]
            self._dirty = False
        if len(self._sorted_keys) == 0:
            return np.zeros(len(keys), np.int64), np.zeros(len(keys), bool)
        pos = np.searchsorted(self._sorted_keys, keys)
        pos = np.minimum(pos, len(self._sorted_keys) - 1)
        hit = self._sorted_keys[pos] == keys
        return self._sorted_rows[pos], hit

    # -- upload / evict ----------------------------------------------------------------------
    def upload(self, key: int, layout: str, count: int, data, origin, model, depth: int) -> bool:
        """Copy one node's slot bytes into the pool; False when no free range is large enough."""
        count = int(count)
        slot = SlotLayout(layout, count)
        pos, attr = slot.views(data)
        words = attribute_words(layout, attr, count)
        row = self._rows.get(key)
        if row is not None and int(self.count[row]) == count:
            # same node, other colour scheme: only the attribute word changes
            self.attributes.write(words.tobytes(), offset=int(self.start[row]) * 4)
            self.record[row, 6] = LAYOUT_CODE[layout]
            return True
        if row is not None:
            self.evict(key)
        if count == 0:
            return True
        start = self.alloc.alloc(count)
        if start is None:
            return False
        if self._free_rows:
            row = self._free_rows.pop()
        else:
            row = len(self._rows)
            if row >= len(self.count):
                self._grow()
        self.positions.write(np.ascontiguousarray(pos, np.float32).tobytes(), offset=start * 12)
        self.attributes.write(words.tobytes(), offset=start * 4)
        cid = self._cloud_id(model)
        m = self.models[cid]
        o = np.asarray(origin, np.float64).reshape(3)
        self._rows[key] = row
        if 0 <= key < DENSE_KEYS:
            if key >= len(self._dense):
                dense = np.full(max(key + 1, 2 * len(self._dense)), -1, np.int32)
                dense[: len(self._dense)] = self._dense
                self._dense = dense
            self._dense[key] = row
        self.start[row], self.count[row] = start, count
        elevation = m[2, :3] @ o + m[2, 3]
        self.record[row] = (*o, elevation, depth, cid, LAYOUT_CODE[layout], count, start)
        if count:
            z = pos.astype(np.float64) @ m[2, :3] + elevation
            self.z_range = np.array([min(self.z_range[0], z.min()), max(self.z_range[1], z.max())])
        self._dirty = True
        return True

    def set_model(self, keys, model) -> None:
        """Give resident nodes a new float64 model matrix (an interactive cloud transform).

        The matrix the nodes use is replaced in place when no other resident node shares it, so
        a drag does not use up the MAX_CLOUDS matrices; else the nodes get a new matrix index.
        Nodes uploaded later with the same matrix find it by value.
        """
        model = np.asarray(model, np.float64).reshape(4, 4)
        rows, hit = self.rows_of(np.asarray(list(keys), np.int64))
        rows = np.asarray(rows, np.int64)[hit]
        target = self._model_ids.get(model.tobytes())
        if target is None:
            live = np.fromiter(self._rows.values(), np.int64, len(self._rows))
            mine = set(self.record[rows, 5].astype(int).tolist())
            others = set(self.record[np.setdiff1d(live, rows), 5].astype(int).tolist())
            free = sorted(mine - others)
            if free:
                target = free[0]
                self._model_ids.pop(self.models[target].tobytes(), None)
                self.models[target] = model
                self._model_ids[model.tobytes()] = target
            else:
                target = self._cloud_id(model)
        if len(rows):
            self.record[rows, 5] = target
            self.record[rows, 3] = self.record[rows, 0:3] @ model[2, :3] + model[2, 3]

    def evict(self, key: int) -> None:
        row = self._rows.pop(key, None)
        if row is None:
            return
        self.alloc.free(int(self.start[row]))
        self.count[row] = 0
        self.record[row] = 0
        if 0 <= key < len(self._dense):
            self._dense[key] = -1
        self._free_rows.append(row)
        self._dirty = True

    def _grow(self) -> None:
        for name in ("start", "count", "record"):
            a = getattr(self, name)
            b = np.zeros((len(a) * 2,) + a.shape[1:], a.dtype)
            b[: len(a)] = a
            setattr(self, name, b)

    def release(self) -> None:
        self.positions.release()
        self.attributes.release()
