"""Stitch bucket subtrees under the top of the tree and finish the additive LoD above them.

The top tree was split on a sample (approximate medians, so buckets are balanced to within the
sample's error); its inner nodes take their representative points from the bucket roots' own
points, bottom-up, exactly as inside a bucket. Node ids: the top structure first (root = 0), then
each bucket's nodes in its local order, so every parent precedes its children.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyarrow as pa

from protocol.dataset import NodeTable

from . import kernels
from .partition import open_boxes
from .subtree import SubtreeResult, arrow_schema, subtree_counts
from .tasks import TopRouting


@dataclass
class TopTree:
    parent: np.ndarray
    child_lo: np.ndarray
    child_hi: np.ndarray
    split_axis: np.ndarray
    split_value: np.ndarray
    bucket: np.ndarray  # bucket index of a leaf, -1 for inner nodes

    @classmethod
    def single(cls) -> TopTree:
        m1 = np.array([-1], np.int32)
        return cls(m1, m1, m1, np.array([-1], np.int8), np.zeros(1, np.int64), np.zeros(1, np.int32))

    @classmethod
    def from_sample(cls, sample: np.ndarray, leaf_size: int) -> TopTree:
        """The top of the tree on an (s, 3) sample: its leaves of at most ``leaf_size`` sample
        points are the buckets."""
        x, y, z = (np.ascontiguousarray(sample[:, a]) for a in range(3))
        _, _, parent, lo, hi, _, axis, split, _ = kernels.kd_build(
            x, y, z, np.arange(len(sample), dtype=np.int64), leaf_size
        )
        leaves = np.flatnonzero(lo < 0)
        bucket = np.full(len(parent), -1, np.int32)
        bucket[leaves] = np.arange(len(leaves), dtype=np.int32)
        return cls(parent, lo, hi, axis, split, bucket)

    def routing(self) -> TopRouting:
        return TopRouting(
            self.split_axis,
            self.split_value,
            self.child_lo,
            self.child_hi,
            self.bucket,
            int((self.bucket >= 0).sum()),
            open_boxes(self.split_axis, self.split_value, self.child_lo, self.child_hi),
        )


def _resolve(top: TopTree, results: list[SubtreeResult | None]):
    """Top structure without empty buckets: ('b', bucket) leaves and ('t', node, lo, hi) inners."""

    def walk(v: int):
        if top.child_lo[v] < 0:
            r = results[top.bucket[v]]
            return ("b", int(top.bucket[v])) if r is not None and len(r.own_count) else None
        a, c = walk(int(top.child_lo[v])), walk(int(top.child_hi[v]))
        if a is None or c is None:
            return a if c is None else c
        return ("t", v, a, c)

    return walk(0)


def _concat(dicts: list[dict]) -> dict:
    return {k: np.concatenate([d[k] for d in dicts]) for k in dicts[0]}


def assemble(
    top: TopTree,
    results: list[SubtreeResult | None],
    attributes,
    sample_target: int,
    top_file: str,
    bucket_files: dict[int, int],
):
    """Returns (NodeTable in grid units is finished by the caller, per-node arrays) -- see build."""
    root = _resolve(top, results)
    if root is None:
        raise ValueError("no points")
    # Flatten the top structure, parents first.
    flat: list[tuple] = []
    queue = [(root, -1, 0)]
    while queue:
        item, parent, depth = queue.pop(0)
        idx = len(flat)
        flat.append((item, parent, depth))
        if item[0] == "t":
            queue.append((item[2], idx, depth + 1))
            queue.append((item[3], idx, depth + 1))
    nt = len(flat)
    kids = [[] for _ in range(nt)]
    for i, (_, p, _) in enumerate(flat):
        if p >= 0:
            kids[p].append(i)
    box = np.zeros((nt, 6), np.int64)  # tight over each node's final points and its subtree's
    cell = np.zeros(nt, np.float64)
    own = np.zeros(nt, np.int64)
    batch = np.zeros(nt, np.int64)  # the node's record batch in the top file
    schema = arrow_schema(attributes)

    def finished(i: int, cols: dict, child_boxes: list) -> None:
        """Node ``i``'s points are final: its batch goes to the top file now, its box is known."""
        stack = np.stack([kernels.own_box(cols["X"], cols["Y"], cols["Z"]), *child_boxes])
        box[i, :3], box[i, 3:] = stack[:, :3].min(axis=0), stack[:, 3:].max(axis=0)
        own[i] = len(cols["X"])
        batch[i] = written[0]
        writer.write_batch(pa.RecordBatch.from_arrays([pa.array(cols[n]) for n in schema.names], schema=schema))
        written[0] += 1

    def sampled(i: int) -> dict:
        """Node ``i``'s candidate points, bottom-up (children have larger flat indices): a bucket
        root's own, or what a top node takes from its two children's, whose remainder is then
        final. Depth first, so only the nodes on one path hold points, not every bucket's root."""
        item = flat[i][0]
        if item[0] == "b":
            r = results[item[1]]
            box[i] = r.box[0]
            return r.root_points()
        a, c = kids[i]
        ca, cc = sampled(a), sampled(c)
        box[i, :3] = np.minimum(box[a, :3], box[c, :3])
        box[i, 3:] = np.maximum(box[a, 3:], box[c, 3:])
        na, m = len(ca["X"]), len(ca["X"]) + len(cc["X"])
        want = min(sample_target, m // 2)
        if want < 1:
            mine, rest_a, rest_c = {k: v[:0] for k, v in ca.items()}, ca, cc
        else:
            cand = _concat([ca, cc])
            picked, cell[i] = kernels.grid_sample(
                cand["X"], cand["Y"], cand["Z"], np.arange(m, dtype=np.int64), box[i, :3], box[i, 3:], want
            )
            side = np.zeros(m, np.int32)
            side[na:] = 1
            kernels.keep_one(picked, np.arange(m, dtype=np.int64), side, 0, 1)
            take = np.zeros(m, bool)
            take[picked[picked >= 0]] = True
            mine = {k: v[take] for k, v in cand.items()}
            rest_a = {k: v[:na][~take[:na]] for k, v in cand.items()}
            rest_c = {k: v[na:][~take[na:]] for k, v in cand.items()}
        for k, rest in ((a, rest_a), (c, rest_c)):
            finished(k, rest, _child_boxes(k))
        return mine

    def _child_boxes(i: int) -> list:
        item = flat[i][0]
        if item[0] == "t":
            return [box[k] for k in kids[i]]
        r = results[item[1]]
        return [r.box[c] for c in (r.child_lo[0], r.child_hi[0]) if c >= 0]

    written = [0]
    with pa.OSFile(top_file, "wb") as sink, pa.ipc.new_file(sink, schema) as writer:
        finished(0, sampled(0), _child_boxes(0))

    # Global arrays: top structure, then each bucket's non-root nodes.
    parts = {k: [] for k in ("parent", "clo", "chi", "depth", "axis", "split", "box", "own", "cell", "file", "batch")}
    top_of_bucket: dict[int, int] = {}
    for i, (item, p, d) in enumerate(flat):
        parts["parent"].append([p])
        parts["depth"].append([d])
        parts["box"].append(box[i : i + 1])
        parts["own"].append([own[i]])
        parts["file"].append([0])
        parts["batch"].append([batch[i]])
        if item[0] == "t":
            a, c = kids[i]
            parts["clo"].append([a])
            parts["chi"].append([c])
            parts["axis"].append([top.split_axis[item[1]]])
            parts["split"].append([top.split_value[item[1]]])
            parts["cell"].append([cell[i]])
        else:
            top_of_bucket[item[1]] = i
            r = results[item[1]]
            parts["axis"].append([r.split_axis[0]])
            parts["split"].append([r.split_value[0]])
            parts["cell"].append([r.cell[0]])
            parts["clo"].append([-2])
            parts["chi"].append([-2])  # patched below
    base = nt
    clo_fix = {}
    for b, i in sorted(top_of_bucket.items(), key=lambda t: t[1]):
        r = results[b]
        k = len(r.parent) - 1
        gid = lambda local: np.where(local > 0, local + base - 1, np.where(local == 0, i, -1))  # noqa: B023 - called in this iteration only
        clo_fix[i] = (int(gid(np.array([r.child_lo[0]]))[0]), int(gid(np.array([r.child_hi[0]]))[0]))
        if k:
            sl = slice(1, None)
            parts["parent"].append(gid(r.parent[sl]))
            parts["clo"].append(gid(r.child_lo[sl]))
            parts["chi"].append(gid(r.child_hi[sl]))
            parts["depth"].append(r.depth[sl] + flat[i][2])
            parts["axis"].append(r.split_axis[sl])
            parts["split"].append(r.split_value[sl])
            parts["box"].append(r.box[sl])
            parts["own"].append(r.own_count[sl])
            parts["cell"].append(r.cell[sl])
            parts["file"].append(np.full(k, bucket_files[b], np.int32))
            parts["batch"].append(r.batch[sl])
        base += k
    out = {k: np.concatenate([np.asarray(a) for a in v]) for k, v in parts.items()}
    for i, (lo, hi) in clo_fix.items():
        out["clo"][i], out["chi"][i] = lo, hi
    out["sub"] = subtree_counts(out["parent"], out["own"])
    return out


def to_node_table(g: dict, scale: np.ndarray, offset: np.ndarray) -> NodeTable:
    """Grid-unit arrays -> the on-disk NodeTable in world units (float64)."""
    box = g["box"].astype(np.float64)
    bmin = box[:, :3] * scale + offset
    bmax = box[:, 3:] * scale + offset
    axis = g["axis"].astype(np.int8)
    leaf = g["clo"] < 0
    split = np.where(leaf, np.nan, g["split"] * scale[np.clip(axis, 0, 2)] + offset[np.clip(axis, 0, 2)])
    ext = np.sort(np.maximum(bmax - bmin, 0.0), axis=1)
    area = ext[:, 1] * ext[:, 2]
    own = np.maximum(g["own"], 1)
    leaf_spacing = np.where(area > 0, np.sqrt(area / own), ext[:, 2] / own)
    spacing = np.where(leaf | (g["cell"] <= 0), leaf_spacing, g["cell"] * float(np.max(scale)))
    spacing = np.where(spacing > 0, spacing, float(np.max(scale)))
    axis = np.where(leaf, -1, axis).astype(np.int8)
    return NodeTable(
        parent=g["parent"].astype(np.int32),
        child_lo=g["clo"].astype(np.int32),
        child_hi=g["chi"].astype(np.int32),
        depth=g["depth"].astype(np.int16),
        split_axis=axis,
        split_value=split.astype(np.float64),
        bbox_min=bmin,
        bbox_max=bmax,
        own_count=g["own"].astype(np.int64),
        subtree_count=g["sub"].astype(np.int64),
        spacing=spacing.astype(np.float64),
        file=g["file"].astype(np.int32),
        batch=g["batch"].astype(np.int32),
    )
