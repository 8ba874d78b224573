"""What a built dataset holds (:func:`summarize`) and whether it is sound (:func:`check`).

Why a checker: a dataset is written once and read by every other service; a half-written,
hand-edited or mis-built one shows up as holes or popping in VR, far from its cause. ``check``
verifies every invariant the readers rely on, node by node (one node's coordinates in memory at a
time, so it runs on datasets of any size), and says what is wrong in one sentence per problem.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from protocol.crs import crs_name, epsg_of
from protocol.dataset import COORDINATE_COLUMNS, Dataset, open_dataset

MAX_PER_KIND = 10  # problems of one kind reported before "and N more"


def size_on_disk(path: Path) -> tuple[int, int]:
    files = [p for p in path.rglob("*") if p.is_file()]
    return sum(p.stat().st_size for p in files), len(files)


def remote_size(ds: Dataset) -> tuple[int, int]:
    """(bytes, files) of a remote dataset: its points files' sizes (known from their footers'
    fetches) and the hierarchy, without listing the bucket."""
    points = sum(f.size for f in ds._files if f is not None)
    return points + ds.small_file_bytes, len(ds.meta.point_files) + 2


def summarize(path: str) -> dict:
    with open_dataset(path) as ds:
        m, n = ds.meta, ds.nodes
        leaves = n.own_count[n.is_leaf]
        size, files = size_on_disk(ds.path) if ds.path is not None else remote_size(ds)
        ext = np.asarray(m.bbox_max) - np.asarray(m.bbox_min)
        return {
            "path": ds.location,
            "name": m.name,
            "points": int(m.point_count),
            "nodes": int(m.node_count),
            "depth": int(m.depth),
            "leaves": len(leaves),
            "leaf_points": {
                "min": int(leaves.min()) if len(leaves) else 0,
                "mean": float(leaves.mean()) if len(leaves) else 0.0,
                "max": int(leaves.max()) if len(leaves) else 0,
            },
            "bbox_min": list(m.bbox_min),
            "bbox_max": list(m.bbox_max),
            "extent": [float(v) for v in ext],
            "scale": list(m.scale),
            "offset": list(m.offset),
            "crs": {
                "epsg": epsg_of(m.crs_wkt, m.crs_geotiff_keys),
                "name": crs_name(m.crs_wkt),
                "wkt": m.crs_wkt,
                "has_geotiff_keys": m.crs_geotiff_keys is not None,
            },
            "attributes": [{"name": a.name, "dtype": a.dtype} for a in m.attributes],
            "rgb_bits": m.rgb_bits,
            "source_format": m.source_format,
            "source_files": list(m.source_files),
            "las_point_format": m.las_point_format,
            "las_version": m.las_version,
            "size_bytes": size,
            "files": files,
            "build": {k: v for k, v in m.build.items() if k != "crs_vlrs"},
            "crs_vlrs": len(m.build.get("crs_vlrs", []) or []),
            "format_version": m.format_version,
        }


class _Problems:
    def __init__(self):
        self.items: list[str] = []
        self.counts: dict[str, int] = {}

    def add(self, kind: str, sentence: str) -> None:
        """Record a problem; ``kind`` groups them so one systematic fault does not flood the output."""
        c = self.counts.get(kind, 0) + 1
        self.counts[kind] = c
        if c <= MAX_PER_KIND:
            self.items.append(sentence)

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def sentences(self) -> list[str]:
        more = [
            f"... and {c - MAX_PER_KIND:,} more problems of the kind '{k}'."
            for k, c in self.counts.items()
            if c > MAX_PER_KIND
        ]
        return self.items + more


@dataclass(frozen=True)
class CheckReport:
    problems: list[str]  # one sentence each, at most MAX_PER_KIND of a kind, then "... and N more"
    notes: list[str]
    problem_count: int  # every problem found, the ones summarised by "... and N more" included


def check(path: str) -> tuple[list[str], list[str]]:
    """Every invariant of the dataset format: (problems, notes). No problems: the dataset is sound.

    Notes are findings readers survive: a box that holds its subtree's points but is larger than
    their tight box still culls correctly, it only culls less.
    """
    report = check_report(path)
    return report.problems, report.notes


def check_report(path: str) -> CheckReport:
    p, notes = _Problems(), _Problems()
    with open_dataset(path) as ds:
        _check_files(ds, p)
        _check_meta(ds, p)
        _check_tree(ds, p)
        _check_points(ds, p, notes)
    return CheckReport(p.sentences(), notes.sentences(), p.total)


def coordinate_tolerance(ds: Dataset) -> float:
    """How far two world coordinates of one grid point may differ and still be the same value.

    A millionth of the grid step where float64 is fine enough, and a few units in the last place
    of the largest coordinate where it is not: at 1e8 m one float64 step is 1.5e-8 m, so a
    tolerance of a millionth of a millimetre adds nothing to a split value there and two equal
    floats would compare as out of order.
    """
    magnitude = float(np.max(np.abs(np.concatenate([ds.offset, ds.meta.bbox_min, ds.meta.bbox_max]))))
    return max(1e-6 * float(np.max(ds.scale)), 4 * float(np.spacing(magnitude)))


def _node_list(nodes) -> str:
    """Node ids as ranges: ``3-9, 12, 15-16``."""
    out, nodes = [], [int(v) for v in nodes]
    start = prev = None
    for v in nodes + [None]:
        if start is not None and v == prev + 1:
            prev = v
            continue
        if start is not None:
            out.append(f"{start}" if start == prev else f"{start}-{prev}")
        start = prev = v
    return ", ".join(out)


def _check_files(ds: Dataset, p: _Problems) -> None:
    """Each point file that does not open, and the nodes it takes with it."""
    for fi, why in ds.damaged.items():
        nodes = np.flatnonzero(ds.nodes.file == fi)
        p.add("file", f"{why.rstrip('.')}: {len(nodes):,} node(s) lost ({_node_list(nodes)}).")


def _check_meta(ds: Dataset, p: _Problems) -> None:
    m, n = ds.meta, ds.nodes
    if len(n) != m.node_count:
        p.add("meta", f"meta.json says {m.node_count:,} nodes but the hierarchy has {len(n):,}.")
    total = int(n.own_count.sum())
    if total != m.point_count:
        p.add("meta", f"meta.json says {m.point_count:,} points but the nodes hold {total:,}.")
    if len(n) and int(n.subtree_count[0]) != m.point_count:
        p.add(
            "meta",
            f"the root's subtree_count is {int(n.subtree_count[0]):,} but meta.json says {m.point_count:,} points.",
        )
    if len(n) and int(n.depth.max()) != m.depth:
        p.add("meta", f"meta.json says depth {m.depth} but the deepest node has depth {int(n.depth.max())}.")
    schema = ds.schema
    for col in COORDINATE_COLUMNS:
        if col not in schema.names:
            p.add("meta", f"the point files have no {col!r} column.")
        elif str(np.dtype(schema.field(col).type.to_pandas_dtype())) != "int32":
            p.add("meta", f"column {col!r} is {schema.field(col).type}, not int32.")
    for a in m.attributes:
        if a.name not in schema.names:
            p.add("meta", f"column {a.name!r} is in meta.json but not in the point files.")
        elif str(np.dtype(schema.field(a.name).type.to_pandas_dtype())) != str(np.dtype(a.dtype)):
            p.add(
                "meta",
                f"column {a.name!r} is {np.dtype(schema.field(a.name).type.to_pandas_dtype())} "
                f"in the point files but {a.dtype} in meta.json.",
            )


def _check_tree(ds: Dataset, p: _Problems) -> None:
    n = ds.nodes
    count = len(n)
    if count == 0:
        p.add("tree", "the hierarchy has no nodes.")
        return
    if n.parent[0] != -1:
        p.add("tree", f"the root (node 0) has parent {int(n.parent[0])} instead of -1.")
    seen = np.zeros(count, np.int64)
    tol = coordinate_tolerance(ds)
    for i in range(count):
        kids = [int(c) for c in (n.child_lo[i], n.child_hi[i])]
        if kids == [-1, -1]:
            if n.split_axis[i] != -1:
                p.add("tree", f"leaf node {i} has split axis {int(n.split_axis[i])} instead of -1.")
            if int(n.subtree_count[i]) != int(n.own_count[i]):
                p.add(
                    "count",
                    f"leaf node {i} has subtree_count {int(n.subtree_count[i]):,} but own_count {int(n.own_count[i]):,}.",
                )
            continue
        if min(kids) < 0 or max(kids) >= count or min(kids) <= i:
            p.add("tree", f"node {i} has invalid children {kids} (must be both set, > {i} and < {count}).")
            continue
        for c in kids:
            seen[c] += 1
            if n.parent[c] != i:
                p.add("tree", f"node {c} is a child of node {i} but names {int(n.parent[c])} as its parent.")
            if n.depth[c] != n.depth[i] + 1:
                p.add("tree", f"node {c} has depth {int(n.depth[c])} but its parent {i} has depth {int(n.depth[i])}.")
            if np.any(n.bbox_min[c] < n.bbox_min[i] - tol) or np.any(n.bbox_max[c] > n.bbox_max[i] + tol):
                p.add("bbox", f"node {c}'s box is not inside its parent {i}'s box.")
        want = int(n.own_count[i]) + int(n.subtree_count[kids[0]]) + int(n.subtree_count[kids[1]])
        if int(n.subtree_count[i]) != want:
            p.add("count", f"node {i} has subtree_count {int(n.subtree_count[i]):,} but own + children = {want:,}.")
        a, s = int(n.split_axis[i]), float(n.split_value[i])
        if a not in (0, 1, 2) or not np.isfinite(s):
            p.add("split", f"inner node {i} has split axis {a} and value {_num(s)} (need 0-2 and a finite value).")
            continue
        lo, hi = kids
        if n.subtree_count[lo] and n.bbox_max[lo, a] >= s + tol:
            p.add(
                "split",
                f"node {i} splits axis {'xyz'[a]} at {_num(s)} but its lower child {lo} reaches {_num(n.bbox_max[lo, a])}.",
            )
        if n.subtree_count[hi] and n.bbox_min[hi, a] < s - tol:
            p.add(
                "split",
                f"node {i} splits axis {'xyz'[a]} at {_num(s)} but its upper child {hi} starts at {_num(n.bbox_min[hi, a])}.",
            )
    orphans = np.flatnonzero(seen[1:] != 1) + 1
    for c in orphans[:MAX_PER_KIND]:
        p.add("tree", f"node {int(c)} is reachable from {int(seen[c])} parents instead of exactly one.")


def _check_points(ds: Dataset, p: _Problems, notes: _Problems) -> None:
    """Each node's batch: readable, own_count rows, points inside its box, boxes tight."""
    from .export import NodeReader

    n = ds.nodes
    scale, offset = ds.scale, ds.offset
    tol = coordinate_tolerance(ds)
    reader = NodeReader(ds)
    lo_box = np.full((len(n), 3), np.inf)  # tight box of each subtree, from the points
    hi_box = np.full((len(n), 3), -np.inf)
    for i in range(len(n)):
        fi = int(n.file[i])
        if fi in ds.damaged:
            continue  # named with its file by _check_files
        try:
            batch = reader.read(i)
        except Exception as exc:  # damaged files raise Arrow's or the OS's errors
            why = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            p.add("read", f"{ds.point_file_where(fi)}: node {i} cannot be read ({why}).")
            continue
        if batch.num_rows != int(n.own_count[i]):
            p.add("rows", f"node {i} has {batch.num_rows:,} points but own_count {int(n.own_count[i]):,}.")
        if batch.num_rows == 0:
            continue
        xyz = np.stack([batch.column(c).to_numpy() for c in COORDINATE_COLUMNS], axis=1) * scale + offset
        mn, mx = xyz.min(axis=0), xyz.max(axis=0)
        lo_box[i], hi_box[i] = mn, mx
        if np.any(mn < n.bbox_min[i] - tol) or np.any(mx > n.bbox_max[i] + tol):
            p.add(
                "inside",
                f"node {i} has points outside its box (points span {_box(mn, mx)}, box {_box(n.bbox_min[i], n.bbox_max[i])}).",
            )
    reader.close()
    for i in range(len(n) - 1, -1, -1):  # children have larger ids: fold boxes upwards
        par = int(n.parent[i])
        if 0 <= par < i:
            lo_box[par] = np.minimum(lo_box[par], lo_box[i])
            hi_box[par] = np.maximum(hi_box[par], hi_box[i])
    loose = [
        i
        for i in range(len(n))
        if n.subtree_count[i]
        and np.isfinite(lo_box[i]).all()
        and (np.any(np.abs(lo_box[i] - n.bbox_min[i]) > tol) or np.any(np.abs(hi_box[i] - n.bbox_max[i]) > tol))
    ]
    if loose:
        i = loose[0]
        notes.add(
            "tight",
            f"{len(loose):,} of {len(n):,} node boxes are larger than the tight box of their subtree's "
            f"points (e.g. node {i}: {_box(n.bbox_min[i], n.bbox_max[i])} holds "
            f"{_box(lo_box[i], hi_box[i])}); they still contain every point, culling is only looser.",
        )


def _num(v) -> str:
    """A coordinate as Python writes a float: every digit that tells it apart, no numpy type name."""
    return repr(float(v))


def _box(mn, mx) -> str:
    return "[" + ", ".join(f"{a:.3f}..{b:.3f}" for a, b in zip(mn, mx)) + "]"
