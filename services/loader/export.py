"""Write a dataset (all of it, a box of it, or its LoD down to a depth) back to LAS/LAZ.

Why exact: the dataset keeps the input's quantized integers and raw attribute values, so a full
export of a dataset built from LAS writes the same point records (as a multiset: nodes reorder
them) with the original scales, offsets, point format, version and CRS VLRs -- the round trip
is lossless and tests can compare records byte for byte. Datasets from float formats (PLY, CSV,
E57) become LAS 1.4 point format 6/7 (classification up to 255), their 8-bit colours widened to
16 bits and columns LAS has no field for written as extra bytes.

Streaming: node by node (node boxes prune the tree for ``bbox``), one node's records in memory at
a time, into a temporary file beside the target that is renamed over it only when complete.
"""

from __future__ import annotations

import base64
import os
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import laspy
import numpy as np
import pyarrow as pa

from protocol.dataset import COORDINATE_COLUMNS, Dataset, open_dataset
from services.runtime.errors import UserError

#: laspy's composite fields: the dataset stores their parts (return_number, ...) instead
PACKED = {"bit_fields", "raw_classification", "classification_flags"}


class NodeReader:
    """Every column of a node's record batch as stored (no row-count check: ``pcvr info --check``
    reports a wrong count itself), read by byte range into memory that is freed after use, so
    reading every node does not grow the process to the dataset's size."""

    def __init__(self, ds: Dataset):
        self.ds = ds

    def read(self, node: int) -> pa.RecordBatch:
        return self.ds.read_batch(node)

    def close(self) -> None:
        pass


def select_nodes(ds: Dataset, box: np.ndarray | None, level: int | None) -> Iterator[tuple[int, bool]]:
    """(node, fully inside ``box``) for every node to write, pruning subtrees outside the box."""
    n = ds.nodes
    if len(n) == 0:
        return
    stack = [0]
    while stack:
        i = stack.pop()
        if level is not None and n.depth[i] > level:
            continue
        inside = True
        if box is not None:
            lo, hi = n.bbox_min[i], n.bbox_max[i]
            if np.any(hi < box[0]) or np.any(lo > box[1]):
                continue  # boxes nest: the whole subtree is outside
            inside = bool(np.all(lo >= box[0]) and np.all(hi <= box[1]))
        yield i, inside
        stack.extend(c for c in (int(n.child_hi[i]), int(n.child_lo[i])) if c >= 0)


def parse_box(values: Sequence[float] | None, ds: Dataset) -> np.ndarray | None:
    if values is None:
        return None
    v = [float(x) for x in values]
    if len(v) not in (4, 6):
        raise UserError(f"--bbox takes 4 (xmin ymin xmax ymax) or 6 values (... zmin zmax), got {len(v)}.")
    lo = np.array([v[0], v[1], v[4] if len(v) == 6 else -np.inf])
    hi = np.array([v[2], v[3], v[5] if len(v) == 6 else np.inf])
    bad = [axis for axis, a, b in zip("xyz", lo, hi) if a > b]
    if bad:
        a = "xyz".index(bad[0])
        raise UserError(f"--bbox {bad[0]} minimum {lo[a]:g} is larger than its {bad[0]} maximum {hi[a]:g}.")
    return np.stack([lo, hi])


def _header(ds: Dataset, columns: list[str]) -> tuple[laspy.LasHeader, dict]:
    m = ds.meta
    names = set(columns)
    widen = {}
    if m.las_point_format is not None:
        fmt, version = int(m.las_point_format), m.las_version or ("1.4" if m.las_point_format >= 6 else "1.2")
    else:
        fmt, version = (7 if "red" in names else 6), "1.4"
        if m.rgb_bits == 8:
            widen = {c: 257 for c in ("red", "green", "blue")}
    header = laspy.LasHeader(point_format=fmt, version=version)
    have = set(header.point_format.dimension_names)
    extra = [c for c in columns if c not in have and c not in COORDINATE_COLUMNS]
    described = {e["name"]: e for e in m.build.get("extra_bytes", [])}
    for c in extra:
        dt = ds.schema.field(c).type.to_pandas_dtype()
        e = described.get(c)
        if e is None:
            header.add_extra_dim(laspy.ExtraBytesParams(name=c, type=np.dtype(dt)))
        else:  # the input's own descriptor: stored integers written back with their scale/offset
            header.add_extra_dim(
                laspy.ExtraBytesParams(
                    name=c,
                    type=np.dtype(e["type"]),
                    description=e.get("description") or "",
                    scales=None if e.get("scales") is None else np.asarray(e["scales"]),
                    offsets=None if e.get("offsets") is None else np.asarray(e["offsets"]),
                )
            )
    header.scales = np.asarray(m.scale, np.float64)
    header.offsets = np.asarray(m.offset, np.float64)
    vlrs = m.build.get("crs_vlrs") or []
    for v in vlrs:
        header.vlrs.append(
            laspy.VLR(v["user_id"], int(v["record_id"]), v.get("description", ""), base64.b64decode(v["data"]))
        )
    if not vlrs and m.crs_wkt:
        header.vlrs.append(laspy.VLR("LASF_Projection", 2112, "OGC WKT", m.crs_wkt.encode() + b"\0"))
    if header.version.minor >= 4 and any(v.record_id == 2112 for v in header.vlrs):
        header.global_encoding.wkt = True  # LAS 1.4: the CRS is the WKT, not GeoTIFF keys
    header.generating_software = "pcvr export"
    return header, widen


def export(
    dataset: str,
    output: str,
    bbox: Sequence[float] | None = None,
    level: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> dict:
    """Write the selected points of ``dataset`` to ``output`` (.las/.laz); returns a summary."""
    out = Path(output)
    ext = out.suffix.lower()
    if ext not in (".las", ".laz"):
        raise UserError(f"{output}: the output must end in .las or .laz.")
    if not out.parent.is_dir():
        raise UserError(f"{out.parent}: the output's directory does not exist.")
    if level is not None and level < 0:
        raise UserError(f"--level must be 0 or more (got {level}).")
    with open_dataset(dataset) as ds:
        box = parse_box(bbox, ds)
        columns = [c for c in ds.schema.names if c not in PACKED]
        header, widen = _header(ds, columns)
        described = {e["name"] for e in ds.meta.build.get("extra_bytes", [])}
        dims = set(header.point_format.dimension_names)
        tmp = out.parent / f".{out.name}.partial-{os.getpid()}{ext}"
        written, visited = 0, 0
        total = int(ds.nodes.subtree_count[0]) if len(ds.nodes) else 0
        reader = NodeReader(ds)
        try:
            backend = laspy.LazBackend.LazrsParallel if ext == ".laz" else None
            with laspy.open(
                str(tmp), mode="w", header=header, do_compress=(ext == ".laz"), laz_backend=backend
            ) as writer:
                fmt = writer.header.point_format
                for node, inside in select_nodes(ds, box, level):
                    visited += 1
                    batch = reader.read(node)
                    if batch.num_rows == 0:
                        continue
                    cols = {c: batch.column(c).to_numpy(zero_copy_only=False) for c in columns}
                    if not inside:
                        xyz = np.stack([cols[c] for c in COORDINATE_COLUMNS], axis=1) * ds.scale + ds.offset
                        keep = np.all((xyz >= box[0]) & (xyz <= box[1]), axis=1)
                        if not keep.any():
                            continue
                        cols = {c: v[keep] for c, v in cols.items()}
                    rec = laspy.PackedPointRecord.zeros(len(cols["X"]), fmt)
                    for c, v in cols.items():
                        if c in described:
                            rec.array[c] = v  # stored integers, not laspy's scaled view
                        elif c in dims or c in COORDINATE_COLUMNS:
                            rec[c] = v * widen[c] if c in widen else v
                    writer.write_points(rec)
                    written += len(rec)
                    if progress:
                        progress(written, total)
            if written == 0:
                raise UserError(f"{dataset}: no points in the selection (nothing written to {output}).")
            os.replace(tmp, out)
        except BaseException:
            if tmp.exists():
                tmp.unlink()
            raise
        finally:
            reader.close()
    return {
        "output": str(out),
        "points": written,
        "nodes": visited,
        "point_format": header.point_format.id,
        "version": str(header.version),
    }
