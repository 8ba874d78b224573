"""Build one bucket's subtree in memory and write its nodes as Arrow record batches.

A bucket is an independent task (thread pool here; a Dask worker later): it takes raw records,
returns the subtree's node table and its root's own points (which the top of the tree may still
sample from), and writes every other node of the subtree to its own IPC file.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyarrow as pa

from . import kernels
from .remote_output import open_sink


@dataclass
class SubtreeResult:
    """A subtree in local node ids (0 = its root), ready to be stitched under the top tree."""

    parent: np.ndarray
    child_lo: np.ndarray
    child_hi: np.ndarray
    depth: np.ndarray  # local depth (root = 0)
    split_axis: np.ndarray
    split_value: np.ndarray  # quantized
    box: np.ndarray  # (n, 6) int64, tight over the subtree's points
    own_count: np.ndarray
    subtree_count: np.ndarray
    cell: np.ndarray  # sampling cell of inner nodes (grid units), 0 for leaves
    batch: np.ndarray  # batch index in the subtree's file, -1 for the root
    root_columns: dict | None  # root's own points: X, Y, Z and every attribute column
    rgb_peak: int  # largest red/green/blue value (tells 8-bit colours in 16-bit fields)
    file: str | None  # IPC file written (None when the subtree is only a root)
    root_file: str | None = None  # where the root's points wait when not held (spill_root)

    def spill_root(self, path: str) -> None:
        with open(path, "wb") as fh:
            np.savez(fh, **self.root_columns)
        self.root_columns, self.root_file = None, path

    def root_points(self) -> dict:
        if self.root_columns is not None:
            return self.root_columns
        with np.load(self.root_file) as z:
            return {k: z[k] for k in z.files}


def arrow_schema(attributes) -> pa.Schema:
    fields = [pa.field(c, pa.int32()) for c in ("X", "Y", "Z")]
    fields += [pa.field(a.name, pa.from_numpy_dtype(np.dtype(a.dtype))) for a in attributes]
    return pa.schema(fields)


def subtree_counts(parent: np.ndarray, own: np.ndarray) -> np.ndarray:
    """Own counts summed up the tree (children always have larger ids than their parent here)."""
    sub = own.astype(np.int64).copy()
    for v in range(len(parent) - 1, 0, -1):
        sub[parent[v]] += sub[v]
    return sub


def build_subtree(
    raw: np.ndarray, decode, attributes, leaf_size: int, sample_target: int, out_path: str | None
) -> SubtreeResult:
    """Median-split ``raw`` into a kd-tree, sample inner nodes bottom-up, write non-root nodes."""
    n = len(raw)
    x = np.ascontiguousarray(raw["X"])
    y = np.ascontiguousarray(raw["Y"])
    z = np.ascontiguousarray(raw["Z"])
    perm = np.arange(n, dtype=np.int64)
    (start, stop, parent, clo, chi, depth, axis, split, box) = kernels.kd_build(x, y, z, perm, leaf_size)
    owner, cells = kernels.sample_bottom_up(x, y, z, start, stop, clo, chi, box, sample_target)
    order, first = kernels.counting_sort(owner, len(start))
    own = np.diff(first)
    del owner
    src = perm[order]  # final position -> row of raw
    del perm, order, x, y, z
    # Gather whole records as byte rows (one pass, much faster than per-field fancy indexing),
    # then decode the already ordered records.
    rows = raw.view(np.uint8).reshape(n, raw.dtype.itemsize)
    ordered = np.take(rows, src, axis=0).view(raw.dtype).reshape(n)
    del src, rows
    columns = {c: np.ascontiguousarray(ordered[c]) for c in ("X", "Y", "Z")}
    box = kernels.tight_boxes(columns["X"], columns["Y"], columns["Z"], first, clo, chi)
    columns.update(decode(ordered))
    del ordered
    rgb_peak = max((int(columns[c].max(initial=0)) for c in ("red", "green", "blue") if c in columns), default=0)
    nodes = len(start)
    batch = np.full(nodes, -1, np.int32)
    schema = arrow_schema(attributes)
    names = schema.names
    root_columns = {c: columns[c][first[0] : first[1]].copy() for c in names}
    written = None
    if nodes > 1 and out_path is not None:
        # one Arrow array per column, a zero-copy slice of it per node (the writer stores the
        # slice's values, padded with the next node's bytes, not zeros): a fifth less time than
        # wrapping each node's columns anew
        whole = pa.RecordBatch.from_arrays([pa.array(columns[c]) for c in names], schema=schema)
        with open_sink(out_path) as sink, pa.ipc.new_file(sink, schema) as writer:
            for v in range(1, nodes):
                writer.write_batch(whole.slice(int(first[v]), int(first[v + 1] - first[v])))
        batch[1:] = np.arange(nodes - 1, dtype=np.int32)  # node v is the file's batch v - 1
        written = out_path
    return SubtreeResult(
        parent=parent,
        child_lo=clo,
        child_hi=chi,
        depth=depth,
        split_axis=axis,
        split_value=split,
        box=box,
        own_count=own.astype(np.int64),
        subtree_count=subtree_counts(parent, own),
        cell=cells,
        batch=batch,
        root_columns=root_columns,
        rgb_peak=rgb_peak,
        file=written,
    )
