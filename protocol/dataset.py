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

Why a damaged file is not fatal: a points file truncated (or corrupted) before or while a run reads
it must cost only its nodes. Each file's footer is read with ``pread`` (never through the mapping)
into a table of record-batch byte ranges, and before a node's pages are touched the file's size
now is checked against that node's range, so a truncation is a :class:`DatasetError` naming the
file and the node, not a SIGBUS. A file whose footer does not read is listed in
:attr:`Dataset.damaged` and its nodes refuse to read; the other files serve as before.

Every input point is stored exactly once (additive LoD): a node's own points plus its
descendants' own points are exactly the input points inside its subtree.
"""

from __future__ import annotations

import json
import math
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
        for key, value in raw.items():
            rule = META_FIELD_RULES.get(key)
            if rule is not None and not rule[0](value):
                raise DatasetError(f"{where}: the field {key!r} must be {rule[1]} (it is {_short(value)}).")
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


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_count(v) -> bool:
    return _is_int(v) and v >= 0


def _is_triple(v, positive: bool = False) -> bool:
    return (
        isinstance(v, list)
        and len(v) == 3
        and all((_is_int(x) or isinstance(x, float)) and math.isfinite(x) and (x > 0 or not positive) for x in v)
    )


def _is_dtype(v) -> bool:
    try:
        return isinstance(v, str) and np.dtype(v).kind in "biuf"
    except TypeError:
        return False


def _is_relative_file(v) -> bool:
    return isinstance(v, str) and bool(v) and not os.path.isabs(v) and ".." not in Path(v).parts and "\0" not in v


def _optional(rule):
    return lambda v: v is None or rule(v)


#: meta.json field -> (check of its JSON value, what it must be): a damaged or hand-edited file is
#: one sentence here, not a TypeError deep in a reader.
META_FIELD_RULES = {
    "name": (lambda v: isinstance(v, str), "a string"),
    "point_count": (_is_count, "a whole number >= 0"),
    "node_count": (_is_count, "a whole number >= 0"),
    "depth": (_is_count, "a whole number >= 0"),
    "offset": (_is_triple, "three finite numbers"),
    "scale": (lambda v: _is_triple(v, positive=True), "three positive finite numbers"),
    "bbox_min": (_is_triple, "three finite numbers"),
    "bbox_max": (_is_triple, "three finite numbers"),
    "attributes": (
        lambda v: (
            isinstance(v, list)
            and all(
                isinstance(a, dict)
                and set(a) == {"name", "dtype"}
                and isinstance(a["name"], str)
                and _is_dtype(a["dtype"])
                for a in v
            )
        ),
        'a list of {"name": ..., "dtype": ...} objects with numeric dtypes',
    ),
    "crs_wkt": (_optional(lambda v: isinstance(v, str)), "a string or null"),
    "crs_geotiff_keys": (
        _optional(lambda v: isinstance(v, list) and all(map(_is_int, v))),
        "a list of integers or null",
    ),
    "point_files": (
        lambda v: isinstance(v, list) and all(map(_is_relative_file, v)),
        "a list of file names inside the dataset",
    ),
    "source_files": (lambda v: isinstance(v, list) and all(isinstance(x, str) for x in v), "a list of strings"),
    "source_format": (lambda v: isinstance(v, str), "a string"),
    "las_point_format": (_optional(_is_count), "a point format number or null"),
    "las_version": (_optional(lambda v: isinstance(v, str)), "a string or null"),
    "rgb_bits": (lambda v: _is_int(v) and v in (8, 16), "8 or 16"),
    "build": (lambda v: isinstance(v, dict), "an object"),
    "format_version": (lambda v: isinstance(v, str), "a string"),
}


def _short(value) -> str:
    text = json.dumps(value, ensure_ascii=True)
    return text if len(text) <= 40 else text[:37] + "..."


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
    def from_arrow(cls, table: pa.Table, where: str = HIERARCHY_FILE) -> NodeTable:
        missing = [f.name for f in HIERARCHY_SCHEMA if f.name not in table.column_names]
        if missing:
            raise DatasetError(f"{where} has no column {missing[0]!r}.")
        wrong = [f for f in HIERARCHY_SCHEMA if table.schema.field(f.name).type != f.type]
        if wrong:
            raise DatasetError(
                f"{where}: column {wrong[0].name!r} is {table.schema.field(wrong[0].name).type}, not {wrong[0].type}."
            )
        if table.num_rows == 0:
            raise DatasetError(f"{where} has no nodes.")
        if any(table.column(f.name).null_count for f in HIERARCHY_SCHEMA):
            raise DatasetError(f"{where} has empty (null) cells.")
        c = {name: table.column(name).to_numpy() for name in table.column_names}
        if not np.array_equal(c["id"], np.arange(len(c["id"]))):
            raise DatasetError(f"{where}: its rows are not in node-id order.")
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


ARROW_MAGIC = b"ARROW1"
BLOCK_BYTES = 24  # flatbuffers struct Block {offset: long; metaDataLength: int; (pad); bodyLength: long}
FOOTER_RECORD_BATCHES = 3  # the field of table Footer {version, schema, dictionaries, recordBatches, ...}


def _record_batch_blocks(footer: bytes) -> np.ndarray:
    """``(n, 2)`` int64 ``[start, end)`` byte ranges of the record batches an Arrow file footer
    lists (a flatbuffer, read here by hand: pyarrow does not expose the offsets). ValueError when
    the bytes are not such a footer."""

    def u32(at: int) -> int:
        if not 0 <= at <= len(footer) - 4:
            raise ValueError("an offset points outside the footer")
        return int.from_bytes(footer[at : at + 4], "little")

    table = u32(0)
    vtable = table - int.from_bytes(footer[table : table + 4], "little", signed=True)
    if not 0 <= vtable <= len(footer) - 4:
        raise ValueError("the footer's vtable is outside it")
    vt_size = int.from_bytes(footer[vtable : vtable + 2], "little")
    slot = vtable + 4 + 2 * FOOTER_RECORD_BATCHES
    field_off = int.from_bytes(footer[slot : slot + 2], "little") if slot + 2 <= vtable + vt_size else 0
    if field_off == 0:
        return np.zeros((0, 2), np.int64)
    vec = table + field_off + u32(table + field_off)
    n = u32(vec)
    if vec + 4 + n * BLOCK_BYTES > len(footer):
        raise ValueError("the footer's record batch list runs past its end")
    raw = np.frombuffer(footer, np.int64, count=n * 3, offset=vec + 4).reshape(n, 3)
    start, meta_len, body_len = raw[:, 0], raw[:, 1] & 0xFFFFFFFF, raw[:, 2]
    if n and ((start < 8).any() or (meta_len <= 0).any() or (body_len < 0).any()):
        raise ValueError("a record batch has a negative offset or length")
    return np.stack([start, start + meta_len + body_len], axis=1)


class PointFile:
    """One ``points/*.arrow`` file: memory-mapped, with its record batches' byte ranges (read
    from the footer with ``pread``) and the size it had when opened."""

    def __init__(self, path: Path):
        self.path = path
        self.fd = os.open(path, os.O_RDONLY)
        try:
            size = os.fstat(self.fd).st_size
            tail = os.pread(self.fd, 10, max(size - 10, 0))
            if size < 22 or tail[4:] != ARROW_MAGIC or os.pread(self.fd, 6, 0) != ARROW_MAGIC:
                raise DatasetError(f"{path} is not a whole Arrow file ({size} bytes; truncated?).")
            footer_len = int.from_bytes(tail[:4], "little", signed=True)
            if not 0 < footer_len <= size - 18:
                raise DatasetError(f"{path}: its Arrow footer length ({footer_len}) does not fit the file.")
            try:
                self.blocks = _record_batch_blocks(os.pread(self.fd, footer_len, size - 10 - footer_len))
            except ValueError as exc:
                raise DatasetError(f"{path}: its Arrow footer does not read ({exc}).") from None
            if len(self.blocks) and int(self.blocks[:, 1].max()) > size - 10 - footer_len:
                raise DatasetError(f"{path}: a record batch its footer lists lies beyond the data.")
            with pa.OSFile(str(path)) as f:  # the schema, read (not mapped) once
                self.schema = pa.ipc.open_file(f).schema
            self.map = pa.memory_map(str(path))
        except BaseException:
            os.close(self.fd)
            raise

    def read_batch(self, i: int, what: str) -> pa.RecordBatch:
        """Record batch ``i``, zero-copy from the mapping, once its bytes are known to be there."""
        if not 0 <= i < len(self.blocks):
            raise DatasetError(f"{self.path}: {what} is record batch {i}, the file has {len(self.blocks)}.")
        start, end = (int(v) for v in self.blocks[i])
        size = os.fstat(self.fd).st_size
        if end > size:
            raise DatasetError(f"{self.path} was truncated to {size} bytes: {what} lay at bytes {start}..{end}.")
        try:
            message = pa.ipc.read_message(self.map.read_at(end - start, start))
            return pa.ipc.read_record_batch(message, self.schema)
        except (pa.ArrowInvalid, OSError, EOFError, ValueError) as exc:  # Arrow's errors for bad bytes
            raise DatasetError(f"{self.path}: {what} does not read ({exc.__class__.__name__}: {exc}).") from None

    def close(self) -> None:
        if self.fd >= 0:
            self.map.close()
            os.close(self.fd)
            self.fd = -1


class Dataset:
    """A built dataset opened for reading: meta and hierarchy in memory, points memory-mapped."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        meta_path = self.path / META_FILE
        if not self.path.is_dir():
            raise DatasetError(f"{self.path} is not a pcvr dataset directory (build one with `pcvr build`).")
        if not meta_path.is_file():
            raise DatasetError(f"{self.path} has no {META_FILE}: it is not a complete pcvr dataset.")
        try:
            text = meta_path.read_bytes().decode("utf-8")
        except UnicodeDecodeError as exc:
            raise DatasetError(f"{meta_path} is not UTF-8 text (byte {exc.start}).") from None
        self.meta = DatasetMeta.from_json(text, where=str(meta_path))
        try:
            with pa.OSFile(str(self.path / HIERARCHY_FILE)) as src:
                self.nodes = NodeTable.from_arrow(pa.ipc.open_file(src).read_all(), str(self.path / HIERARCHY_FILE))
        except (OSError, pa.ArrowInvalid) as exc:
            raise DatasetError(f"{self.path / HIERARCHY_FILE} does not read as an Arrow file ({exc}).") from None
        self._files: list[PointFile | None] = []
        self.damaged: dict[int, str] = {}  # point file index -> why it does not read
        for i, f in enumerate(self.meta.point_files):
            try:
                self._files.append(PointFile(self.path / f))
            except (DatasetError, OSError, pa.ArrowInvalid) as exc:
                self._files.append(None)
                self.damaged[i] = (
                    str(exc) if isinstance(exc, DatasetError) else f"{self.path / f} does not read ({exc})."
                )
        if not self._files:
            raise DatasetError(f"{self.path}: meta.json lists no point files.")
        if len(self.damaged) == len(self._files):
            self.close()
            raise DatasetError(f"{self.path}: none of its point files reads ({self.damaged[0]})")
        if len(self.nodes) != self.meta.node_count:
            self.close()
            raise DatasetError(
                f"{self.path}: the hierarchy has {len(self.nodes)} nodes but meta.json says {self.meta.node_count}."
            )

    @property
    def schema(self) -> pa.Schema:
        return next(f for f in self._files if f is not None).schema

    def damaged_nodes(self) -> np.ndarray:
        """The nodes stored in the point files that did not open (sorted node ids)."""
        if not self.damaged:
            return np.zeros(0, np.int64)
        return np.flatnonzero(np.isin(self.nodes.file, list(self.damaged)))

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
        fi = int(self.nodes.file[node])
        if not 0 <= fi < len(self._files):
            raise DatasetError(f"{self.path}: node {node} names point file {fi}, meta.json lists {len(self._files)}.")
        if self._files[fi] is None:
            raise DatasetError(f"node {node} is unreadable: {self.damaged[fi]}")
        batch = self._files[fi].read_batch(int(self.nodes.batch[node]), f"node {node}")
        if batch.num_rows != self.nodes.own_count[node]:
            raise DatasetError(
                f"{self._files[fi].path}: node {node} holds {batch.num_rows} points, the hierarchy says "
                f"{int(self.nodes.own_count[node])}."
            )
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
        for f in getattr(self, "_files", ()):
            if f is not None:
                f.close()

    def __enter__(self) -> Dataset:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def open_dataset(path: str | os.PathLike) -> Dataset:
    return Dataset(path)
