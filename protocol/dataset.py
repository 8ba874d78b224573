"""The on-disk dataset: the contract between `pcvr build` and every reader of its output.

A dataset is a directory (conventionally ``NAME.pcvr``) holding three files:

* ``meta.json``   -- format version, origin/offset and scales (float64), CRS, attribute schema,
  totals, source files and build parameters (:class:`DatasetMeta`).
* ``hierarchy.arrow`` -- one row per kd-tree node (:data:`HIERARCHY_SCHEMA`), row index == node id,
  root == 0.
* ``points/*.arrow`` -- Arrow IPC *files*, one record batch per node; the hierarchy's ``file`` and
  ``batch`` columns say where a node is (several files so subtrees are written in parallel). Columns ``X, Y, Z`` are the exact quantized integers of the input (world = int * scale + offset,
  in float64); the other columns are attributes under laspy's dimension names.

Why Arrow IPC files: they are memory-mappable and random-access per record batch, so a loader
touches only the node it reads and only the columns the active colour scheme needs.

Every input point is stored exactly once (additive LoD): a node's own points plus its
descendants' own points are exactly the input points inside its subtree.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Sequence
from dataclasses import MISSING, asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

FORMAT_NAME = "pcvr-dataset"
FORMAT_VERSION = "1.0"
META_FILE = "meta.json"
HIERARCHY_FILE = "hierarchy.arrow"
POINTS_DIR = "points"

COORDINATE_COLUMNS = ("X", "Y", "Z")

#: One row per node. Bounding boxes are tight over the subtree's points, in world units (float64).
HIERARCHY_SCHEMA = pa.schema(
    [
        ("id", pa.int32()),
        ("parent", pa.int32()),  # -1 for the root
        ("child_lo", pa.int32()),  # child with coordinates <= split_value on split_axis; -1 for a leaf
        ("child_hi", pa.int32()),  # child with coordinates >= split_value (ties may go either way)
        ("depth", pa.int16()),
        ("split_axis", pa.int8()),  # 0, 1, 2; -1 for a leaf
        ("split_value", pa.float64()),  # world units; NaN for a leaf
        ("min_x", pa.float64()),
        ("min_y", pa.float64()),
        ("min_z", pa.float64()),
        ("max_x", pa.float64()),
        ("max_y", pa.float64()),
        ("max_z", pa.float64()),
        ("own_count", pa.int64()),  # points stored in this node's record batch
        ("subtree_count", pa.int64()),  # own points plus all descendants' points
        ("spacing", pa.float64()),  # typical distance between this node's own points (world units)
        ("file", pa.int32()),  # index into DatasetMeta.point_files
        ("batch", pa.int32()),  # record batch index inside that file
    ]
)


class DatasetError(Exception):
    """A dataset is missing, incomplete, or of a format this code cannot read (one sentence)."""


@dataclass(frozen=True)
class AttributeSpec:
    name: str  # laspy dimension name, e.g. "intensity", "classification", "red"
    dtype: str  # numpy dtype string, e.g. "uint16"


@dataclass(frozen=True)
class DatasetMeta:
    name: str
    point_count: int
    node_count: int
    depth: int  # deepest node's depth (root = 0)
    offset: tuple[float, float, float]  # world = int * scale + offset
    scale: tuple[float, float, float]
    bbox_min: tuple[float, float, float]
    bbox_max: tuple[float, float, float]
    attributes: tuple[AttributeSpec, ...]  # every column except X, Y, Z
    crs_wkt: str | None = None  # WKT of the input's CRS, when it had one
    crs_geotiff_keys: tuple[int, ...] | None = None  # raw GeoKeyDirectory when only that was present
    point_files: tuple[str, ...] = ()  # relative to the dataset directory, e.g. "points/0000.arrow"
    source_files: tuple[str, ...] = ()
    source_format: str = ""  # e.g. "LAS 1.2 point format 3"
    las_point_format: int | None = None  # for exporting back with the same layout
    las_version: str | None = None
    rgb_bits: int = 16  # 8 when the 16-bit colour fields hold 8-bit values
    build: dict[str, Any] = field(default_factory=dict)  # leaf size, memory limit, timings...
    format: str = FORMAT_NAME
    format_version: str = FORMAT_VERSION

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=2, sort_keys=True)

    @classmethod
    def from_json(cls, text: str, where: str = "meta.json") -> DatasetMeta:
        try:
            raw = json.loads(text)
        except json.JSONDecodeError as exc:
            raise DatasetError(f"{where} is not valid JSON ({exc.msg} at line {exc.lineno}).") from None
        if not isinstance(raw, dict):
            raise DatasetError(f"{where} does not hold a JSON object.")
        if raw.get("format") != FORMAT_NAME:
            raise DatasetError(f"{where} is not a pcvr dataset (format field is {raw.get('format')!r}).")
        major = str(raw.get("format_version", "0")).split(".")[0]
        if major != FORMAT_VERSION.split(".")[0]:
            raise DatasetError(
                f"{where} has format version {raw.get('format_version')}, this pcvr reads {FORMAT_VERSION}."
            )
        known = {f for f in cls.__dataclass_fields__}
        raw = {k: v for k, v in raw.items() if k in known}  # tolerate fields added by newer minors
        raw["attributes"] = tuple(AttributeSpec(**a) for a in raw.get("attributes", ()))
        for key in ("offset", "scale", "bbox_min", "bbox_max", "source_files", "point_files"):
            if key in raw and raw[key] is not None:
                raw[key] = tuple(raw[key])
        if raw.get("crs_geotiff_keys") is not None:
            raw["crs_geotiff_keys"] = tuple(raw["crs_geotiff_keys"])
        missing = [
            f.name
            for f in cls.__dataclass_fields__.values()
            if f.name not in raw and f.default is MISSING and f.default_factory is MISSING
        ]
        if missing:
            raise DatasetError(f"{where} lacks the field {missing[0]!r}: the dataset is incomplete.")
        return cls(**raw)

    @property
    def attribute_names(self) -> tuple[str, ...]:
        return tuple(a.name for a in self.attributes)


@dataclass(frozen=True)
class NodeTable:
    """The hierarchy as numpy columns (struct of arrays): cheap to traverse in LoD selection."""

    parent: np.ndarray
    child_lo: np.ndarray
    child_hi: np.ndarray
    depth: np.ndarray
    split_axis: np.ndarray
    split_value: np.ndarray
    bbox_min: np.ndarray  # (n, 3) float64
    bbox_max: np.ndarray  # (n, 3) float64
    own_count: np.ndarray
    subtree_count: np.ndarray
    spacing: np.ndarray
    file: np.ndarray
    batch: np.ndarray

    def __len__(self) -> int:
        return len(self.parent)

    @property
    def is_leaf(self) -> np.ndarray:
        return self.child_lo < 0

    def children(self, node: int) -> tuple[int, ...]:
        return tuple(int(c) for c in (self.child_lo[node], self.child_hi[node]) if c >= 0)

    def to_arrow(self) -> pa.Table:
        n = len(self)
        cols = {
            "id": np.arange(n, dtype=np.int32),
            "parent": self.parent,
            "child_lo": self.child_lo,
            "child_hi": self.child_hi,
            "depth": self.depth,
            "split_axis": self.split_axis,
            "split_value": self.split_value,
            "min_x": self.bbox_min[:, 0],
            "min_y": self.bbox_min[:, 1],
            "min_z": self.bbox_min[:, 2],
            "max_x": self.bbox_max[:, 0],
            "max_y": self.bbox_max[:, 1],
            "max_z": self.bbox_max[:, 2],
            "own_count": self.own_count,
            "subtree_count": self.subtree_count,
            "spacing": self.spacing,
            "file": self.file,
            "batch": self.batch,
        }
        arrays = [
            pa.array(np.ascontiguousarray(cols[f.name]).astype(f.type.to_pandas_dtype()), type=f.type)
            for f in HIERARCHY_SCHEMA
        ]
        return pa.Table.from_arrays(arrays, schema=HIERARCHY_SCHEMA)

    @classmethod
    def from_arrow(cls, table: pa.Table) -> NodeTable:
        missing = [f.name for f in HIERARCHY_SCHEMA if f.name not in table.column_names]
        if missing:
            raise DatasetError(f"hierarchy.arrow has no column {missing[0]!r}.")
        c = {name: table.column(name).to_numpy() for name in table.column_names}
        if not np.array_equal(c["id"], np.arange(len(c["id"]))):
            raise DatasetError("hierarchy.arrow rows are not in node-id order.")
        return cls(
            parent=c["parent"],
            child_lo=c["child_lo"],
            child_hi=c["child_hi"],
            depth=c["depth"],
            split_axis=c["split_axis"],
            split_value=c["split_value"],
            bbox_min=np.stack([c["min_x"], c["min_y"], c["min_z"]], axis=1),
            bbox_max=np.stack([c["max_x"], c["max_y"], c["max_z"]], axis=1),
            own_count=c["own_count"],
            subtree_count=c["subtree_count"],
            spacing=c["spacing"],
            file=c["file"],
            batch=c["batch"],
        )


class Dataset:
    """A built dataset opened for reading: meta and hierarchy in memory, points memory-mapped."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        meta_path = self.path / META_FILE
        if not self.path.is_dir():
            raise DatasetError(f"{self.path} is not a pcvr dataset directory (build one with `pcvr build`).")
        if not meta_path.is_file():
            raise DatasetError(f"{self.path} has no {META_FILE}: it is not a complete pcvr dataset.")
        self.meta = DatasetMeta.from_json(meta_path.read_text(), where=str(meta_path))
        try:
            with pa.memory_map(str(self.path / HIERARCHY_FILE)) as src:
                self.nodes = NodeTable.from_arrow(pa.ipc.open_file(src).read_all())
            self._maps = []
            for f in self.meta.point_files:
                self._maps.append(pa.memory_map(str(self.path / f)))
            self._files = [pa.ipc.open_file(m) for m in self._maps]
        except (OSError, pa.ArrowInvalid) as exc:
            self.close()
            raise DatasetError(f"{self.path}: cannot read its Arrow files ({exc}).") from None
        if not self._files:
            raise DatasetError(f"{self.path}: meta.json lists no point files.")
        if len(self.nodes) != self.meta.node_count:
            self.close()
            raise DatasetError(
                f"{self.path}: the hierarchy has {len(self.nodes)} nodes but meta.json says {self.meta.node_count}."
            )

    @property
    def schema(self) -> pa.Schema:
        return self._files[0].schema

    @property
    def scale(self) -> np.ndarray:
        return np.asarray(self.meta.scale, dtype=np.float64)

    @property
    def offset(self) -> np.ndarray:
        return np.asarray(self.meta.offset, dtype=np.float64)

    def read_node(self, node: int, columns: Sequence[str] | None = None) -> pa.RecordBatch:
        """One node's points; with ``columns`` only those buffers are touched (zero-copy mmap)."""
        node = int(node)
        if not 0 <= node < len(self.nodes):
            raise DatasetError(f"{self.path}: no node {node} (it has {len(self.nodes)}: 0..{len(self.nodes) - 1}).")
        batch = self._files[self.nodes.file[node]].get_batch(int(self.nodes.batch[node]))
        if columns is not None:
            missing = [c for c in columns if c not in batch.schema.names]
            if missing:
                raise DatasetError(f"{self.path}: no attribute {missing[0]!r} (has {', '.join(batch.schema.names)}).")
            batch = batch.select(list(columns))
        return batch

    def node_xyz_int(self, node: int) -> np.ndarray:
        """(n, 3) int64 quantized coordinates of one node."""
        b = self.read_node(node, COORDINATE_COLUMNS)
        return np.stack([b.column(i).to_numpy() for i in range(3)], axis=1).astype(np.int64)

    def node_xyz_world(self, node: int) -> np.ndarray:
        """(n, 3) float64 world coordinates of one node."""
        return self.node_xyz_int(node) * self.scale + self.offset

    def iter_nodes(self, nodes: Iterable[int] | None = None, columns: Sequence[str] | None = None):
        for n in range(len(self.nodes)) if nodes is None else nodes:
            yield int(n), self.read_node(n, columns)

    def close(self) -> None:
        for m in getattr(self, "_maps", ()):
            m.close()

    def __enter__(self) -> Dataset:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def open_dataset(path: str | os.PathLike) -> Dataset:
    return Dataset(path)
