"""The on-disk dataset: the contract between `pcvr build` and every reader of its output.

A dataset is a directory (conventionally ``NAME.pcvr``) holding three files:

* ``meta.json``   -- format version, origin/offset and scales (float64), CRS, attribute schema,
  totals, source files and build parameters (:class:`DatasetMeta`).
* ``hierarchy.arrow`` -- one row per kd-tree node (:data:`HIERARCHY_SCHEMA`), row index == node id,
  root == 0.
* ``points/*.arrow`` -- Arrow IPC *files*, one record batch per node; the hierarchy's ``file`` and
  ``batch`` columns say where a node is (several files so subtrees are written in parallel). Columns ``X, Y, Z`` are the exact quantized integers of the input (world = int * scale + offset,
  in float64); the other columns are attributes under laspy's dimension names.

Why Arrow IPC files: they are random-access per record batch and per buffer, so a reader fetches
only the node it reads and only the columns the active colour scheme needs: each file's footer
gives the record batches' byte ranges, each batch's metadata its buffers' ranges, and a node read
is those few ranges (``os.pread`` locally, ranged GETs from object storage or HTTP through
:mod:`protocol.storage`), assembled into a message pyarrow reads.

Why a damaged file is not fatal: a points file truncated (or corrupted) before or while a run reads
it must cost only its nodes. Nothing is memory-mapped: a range that comes back short is a
:class:`DatasetError` naming the file and the node, not a SIGBUS. A file whose footer does not
read is listed in :attr:`Dataset.damaged` and its nodes refuse to read; the other files serve as
before. A dataset without ``meta.json`` is not complete (a build writes it last), on disk or remote.

Every input point is stored exactly once (additive LoD): a node's own points plus its
descendants' own points are exactly the input points inside its subtree.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections import OrderedDict
from collections.abc import Iterable, Sequence
from dataclasses import MISSING, asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from protocol.block_cache import BlockCache, default_cache
from protocol.dataset_errors import DatasetError, StorageError
from protocol.storage import TAIL_BYTES, ByteSource, Store, coalesce, is_url, open_store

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
MESSAGE_HEADER_TYPE, MESSAGE_HEADER, MESSAGE_BODY_LENGTH = 1, 2, 3  # fields of table Message
HEADER_RECORD_BATCH = 3  # MessageHeader union: NONE, Schema, DictionaryBatch, RecordBatch
#: fields of table RecordBatch {length, nodes, buffers, compression, variadicBufferCounts}
RECORD_BATCH_LENGTH, RECORD_BATCH_NODES, RECORD_BATCH_BUFFERS, RECORD_BATCH_COMPRESSION = 0, 1, 2, 3
BUFFER_BYTES = 16  # struct Buffer {offset: long; length: long}
FIELD_NODE_BYTES = 16  # struct FieldNode {length: long; null_count: long}
LAYOUTS_KEPT = 4096  # parsed record batch metadata kept per points file (about 1 kB each)
HEAD_BYTES = 16 * 1024  # fetched from a file's start at open: its schema message, usually whole
OPEN_ATTEMPTS = 3  # a points file whose footer fetch times out is tried again before it counts as damaged


class _Flatbuffer:
    """Just enough of the flatbuffers wire format to find tables, vectors and scalars by field
    index, each offset checked against the buffer (ValueError when it points outside)."""

    def __init__(self, data: bytes):
        self.data = data

    def u32(self, at: int) -> int:
        if not 0 <= at <= len(self.data) - 4:
            raise ValueError("an offset points outside the flatbuffer")
        return int.from_bytes(self.data[at : at + 4], "little")

    def root(self) -> int:
        return self.u32(0)

    def field(self, table: int, index: int) -> int:
        """Absolute position of field ``index`` of the table at ``table``; 0 when it is absent."""
        vtable = table - int.from_bytes(self.data[table : table + 4], "little", signed=True)
        if not 0 <= vtable <= len(self.data) - 4:
            raise ValueError("a vtable is outside the flatbuffer")
        vt_size = int.from_bytes(self.data[vtable : vtable + 2], "little")
        slot = vtable + 4 + 2 * index
        if slot + 2 > vtable + vt_size:
            return 0
        off = int.from_bytes(self.data[slot : slot + 2], "little")
        return table + off if off else 0

    def target(self, at: int) -> int:
        """Where the offset stored at ``at`` (a table, vector or union) points."""
        return at + self.u32(at)

    def vector(self, at: int, item_bytes: int) -> tuple[int, int]:
        """(start of the items, count) of the vector whose offset is stored at ``at``."""
        vec = self.target(at)
        n = self.u32(vec)
        if vec + 4 + n * item_bytes > len(self.data):
            raise ValueError("a vector runs past the end of the flatbuffer")
        return vec + 4, n

    def i64(self, at: int) -> int:
        if not 0 <= at <= len(self.data) - 8:
            raise ValueError("an offset points outside the flatbuffer")
        return int.from_bytes(self.data[at : at + 8], "little", signed=True)


def _record_batch_blocks(footer: bytes) -> np.ndarray:
    """``(n, 3)`` int64 ``[start, metadata length, body length]`` of the record batches an Arrow
    file footer lists (a flatbuffer, read here by hand: pyarrow does not expose the offsets).
    ValueError when the bytes are not such a footer."""
    fb = _Flatbuffer(footer)
    table = fb.root()
    at = fb.field(table, FOOTER_RECORD_BATCHES)
    if at == 0:
        return np.zeros((0, 3), np.int64)
    items, n = fb.vector(at, BLOCK_BYTES)
    raw = np.frombuffer(footer, np.int64, count=n * 3, offset=items).reshape(n, 3)
    start, meta_len, body_len = raw[:, 0], raw[:, 1] & 0xFFFFFFFF, raw[:, 2]
    if n and ((start < 8).any() or (meta_len <= 0).any() or (body_len < 0).any()):
        raise ValueError("a record batch has a negative offset or length")
    return np.stack([start, meta_len, body_len], axis=1)


def _message_flatbuffer(meta: bytes) -> bytes:
    """The flatbuffer inside an encapsulated IPC message's metadata (continuation marker, length)."""
    at = 8 if meta[:4] == b"\xff\xff\xff\xff" else 4
    n = int.from_bytes(meta[at - 4 : at], "little", signed=True)
    if not 0 < n <= len(meta) - at:
        raise ValueError("the message length does not fit its metadata")
    return meta[at : at + n]


@dataclass(frozen=True)
class BatchLayout:
    """Where a record batch's columns lie in its message body (from its metadata)."""

    rows: int
    body_len: int
    nodes: np.ndarray  # (columns, 2) int64 [length, null_count] per field
    buffers: np.ndarray  # (k, 2) int64 [offset, length] in the body per buffer
    compressed: bool


def _record_batch_layout(meta: bytes) -> BatchLayout:
    """The :class:`BatchLayout` of a record batch message's metadata. ValueError when it is not one."""
    fb = _Flatbuffer(_message_flatbuffer(meta))
    msg = fb.root()
    kind = fb.field(msg, MESSAGE_HEADER_TYPE)
    if kind == 0 or fb.data[kind] != HEADER_RECORD_BATCH:
        raise ValueError("the message is not a record batch")
    header, body_at = fb.field(msg, MESSAGE_HEADER), fb.field(msg, MESSAGE_BODY_LENGTH)
    if header == 0:
        raise ValueError("the record batch message has no header")
    body_len = fb.i64(body_at) if body_at else 0
    table = fb.target(header)
    rows_at = fb.field(table, RECORD_BATCH_LENGTH)
    rows = fb.i64(rows_at) if rows_at else 0
    vectors = []
    for index, item in ((RECORD_BATCH_NODES, FIELD_NODE_BYTES), (RECORD_BATCH_BUFFERS, BUFFER_BYTES)):
        at = fb.field(table, index)
        if at == 0:
            vectors.append(np.zeros((0, 2), np.int64))
            continue
        items, n = fb.vector(at, item)
        vectors.append(np.frombuffer(fb.data, np.int64, count=n * 2, offset=items).reshape(n, 2).copy())
    nodes, buffers = vectors
    if len(buffers) and ((buffers < 0).any() or (buffers.sum(axis=1) > body_len).any()):
        raise ValueError("a buffer lies outside the message body")
    if rows < 0 or (nodes < 0).any():
        raise ValueError("a field has a negative length")
    return BatchLayout(rows, body_len, nodes, buffers, fb.field(table, RECORD_BATCH_COMPRESSION) != 0)


class PointFile:
    """One ``points/*.arrow`` file read by byte range: its record batches' ranges (from the
    footer) and its schema (from its first message), then per node only the batch's metadata and
    the buffers of the columns asked for, each column an Arrow array over the bytes read.

    Why ranges instead of a memory map: one reader for local files and remote objects, a truncated
    file is a short read (checked) instead of a SIGBUS, and the pages of nodes once read do not
    stay resident in the loader."""

    def __init__(self, source: ByteSource):
        self.source = source
        self.name = source.name
        try:
            size, tail = source.tail(TAIL_BYTES)
            self.size = size
            if size < 22 or tail[-6:] != ARROW_MAGIC:
                raise DatasetError(f"{self.name} is not a whole Arrow file ({size} bytes; truncated?).")
            footer_len = int.from_bytes(tail[-10:-6], "little", signed=True)
            if not 0 < footer_len <= size - 18:
                raise DatasetError(f"{self.name}: its Arrow footer length ({footer_len}) does not fit the file.")
            data_end = size - 10 - footer_len
            if footer_len + 10 <= len(tail):
                footer = tail[len(tail) - 10 - footer_len : len(tail) - 10]
            else:
                footer = source.read(data_end, footer_len)
            try:
                blocks = _record_batch_blocks(footer)
            except ValueError as exc:
                raise DatasetError(f"{self.name}: its Arrow footer does not read ({exc}).") from None
            self.blocks = np.stack([blocks[:, 0], blocks.sum(axis=1)], axis=1)  # [start, end)
            self.meta_len = blocks[:, 1]
            if len(self.blocks) and int(self.blocks[:, 1].max()) > data_end:
                raise DatasetError(f"{self.name}: a record batch its footer lists lies beyond the data.")
            self.schema = self._read_schema()
            self._layout = self._buffer_layout(self.schema)
            self._metas: OrderedDict[int, tuple[bytes, BatchLayout | None]] = OrderedDict()
        except BaseException:
            source.close()
            raise

    def _read_schema(self) -> pa.Schema:
        head = self.source.read(0, HEAD_BYTES)
        if head[:6] != ARROW_MAGIC or len(head) < 16:
            raise DatasetError(f"{self.name} is not an Arrow file (its first bytes are not ARROW1).")
        at = 16 if head[8:12] == b"\xff\xff\xff\xff" else 12
        n = int.from_bytes(head[at - 4 : at], "little", signed=True)
        if n <= 0:
            raise DatasetError(f"{self.name}: its schema message has length {n}.")
        if at + n > len(head):
            head = head + self.source.read(len(head), at + n - len(head))
        try:
            return pa.ipc.read_schema(pa.py_buffer(head[8 : at + n]))
        except (pa.ArrowInvalid, OSError, EOFError, ValueError) as exc:
            raise DatasetError(f"{self.name}: its schema does not read ({exc.__class__.__name__}: {exc}).") from None

    @staticmethod
    def _buffer_layout(schema: pa.Schema) -> dict[str, tuple[int, int]] | None:
        """Column -> its (validity, values) buffer indices, when every column is a fixed-width
        number (what ``pcvr build`` writes); None otherwise (whole batches are read)."""
        if not all(pa.types.is_integer(f.type) or pa.types.is_floating(f.type) for f in schema):
            return None
        return {f.name: (2 * i, 2 * i + 1) for i, f in enumerate(schema)}

    def _batch_meta(self, i: int) -> tuple[bytes, BatchLayout | None]:
        """Batch ``i``'s metadata bytes and parsed layout (None for a schema read whole), kept
        for the :data:`LAYOUTS_KEPT` batches read last."""
        got = self._metas.get(i)
        if got is not None:
            self._metas.move_to_end(i)
            return got
        start, meta_len = int(self.blocks[i, 0]), int(self.meta_len[i])
        meta = self.source.read(start, meta_len)
        if len(meta) < meta_len:
            raise _Truncated
        layout = None
        if self._layout is not None:
            layout = _record_batch_layout(meta)
            end = int(self.blocks[i, 1])
            if (
                layout.body_len != end - start - meta_len
                or len(layout.buffers) != 2 * len(self.schema)
                or len(layout.nodes) != len(self.schema)
            ):
                raise ValueError("its buffers do not match the file's schema")
        self._metas[i] = (meta, layout)
        if len(self._metas) > LAYOUTS_KEPT:
            self._metas.popitem(last=False)
        return meta, layout

    def read_batch(self, i: int, what: str, columns: Sequence[str] | None = None) -> pa.RecordBatch:
        """Record batch ``i``: every column (``columns`` None), or only ``columns``, of which
        only the buffers are read, each column an Arrow array over the bytes read."""
        if not 0 <= i < len(self.blocks):
            raise DatasetError(f"{self.name}: {what} is record batch {i}, the file has {len(self.blocks)}.")
        start, end = (int(v) for v in self.blocks[i])
        try:
            meta, layout = self._batch_meta(i)
            if columns is None or layout is None or layout.compressed:
                whole = pa.allocate_buffer(end - start)
                if self.source.read_into(start, memoryview(whole).cast("B")) < end - start:
                    raise _Truncated
                batch = pa.ipc.read_record_batch(pa.ipc.read_message(whole), self.schema)
                return batch if columns is None else batch.select(list(columns))
            return self._read_columns(start + len(meta), layout, columns)
        except _Truncated:
            raise DatasetError(
                f"{self.name} was truncated: {what} lay at bytes {start}..{end}, past the file's end now."
            ) from None
        except StorageError:
            raise
        except (pa.ArrowInvalid, OSError, EOFError, ValueError) as exc:  # Arrow's errors for bad bytes
            raise DatasetError(f"{self.name}: {what} does not read ({exc.__class__.__name__}: {exc}).") from None

    def _read_columns(self, body: int, layout: BatchLayout, columns: Sequence[str]) -> pa.RecordBatch:
        """The arrays of ``columns`` from their buffers alone (a validity buffer only where the
        column has nulls), adjacent buffers fetched as one range."""
        wanted = []  # (column, field index, buffer index, validity buffer index or -1)
        for c in columns:
            fi = self.schema.get_field_index(c)
            if fi < 0:
                raise ValueError(f"the file has no column {c!r}")
            validity, values = self._layout[c]
            wanted.append((c, fi, values, validity if layout.nodes[fi, 1] > 0 else -1))
        needed = [
            tuple(int(v) for v in layout.buffers[k])
            for _, _, values, validity in wanted
            for k in (values, validity)
            if k >= 0
        ]
        if self.source.caches_ranges:  # remote: each buffer its own cache block, shared by every scheme
            got = dict(zip(needed, self.source.read_ranges([(body + off, n) for off, n in needed])))
            if any(len(got[r]) < r[1] for r in needed):
                raise _Truncated

            def piece(k: int):
                return pa.py_buffer(got[tuple(int(v) for v in layout.buffers[k])])

        else:
            chunks = []
            for off, length in coalesce(needed):
                buf = pa.allocate_buffer(length)
                if self.source.read_into(body + off, memoryview(buf).cast("B")) < length:
                    raise _Truncated
                chunks.append((off, length, buf))

            def piece(k: int):
                off, length = (int(v) for v in layout.buffers[k])
                for c_off, c_len, buf in chunks:
                    if c_off <= off and off + length <= c_off + c_len:
                        return buf.slice(off - c_off, length)
                raise ValueError("a buffer was not read")

        arrays, fields = [], []
        for _, fi, values, validity in wanted:
            field = self.schema.field(fi)
            length, nulls = (int(v) for v in layout.nodes[fi])
            arrays.append(
                pa.Array.from_buffers(
                    field.type, length, [piece(validity) if validity >= 0 else None, piece(values)], null_count=nulls
                )
            )
            fields.append(field)
        return pa.RecordBatch.from_arrays(arrays, schema=pa.schema(fields))

    def close(self) -> None:
        self.source.close()


class _Truncated(Exception):
    pass


def _open_point_file(store: Store, rel: str) -> PointFile:
    """A points file, a transient fetch error tried again (with a short pause) before it counts."""
    for attempt in range(OPEN_ATTEMPTS):
        try:
            return PointFile(store.source(rel))
        except StorageError as exc:
            if not exc.transient or attempt == OPEN_ATTEMPTS - 1:
                raise
            time.sleep(0.2 * 2**attempt)
    raise AssertionError("unreachable")


class Dataset:
    """A built dataset opened for reading: meta and hierarchy in memory, nodes read by byte range
    from a local directory or a URL (``s3://bucket/x.pcvr``, ``https://host/x.pcvr``, any fsspec
    URL), remote blocks through ``cache`` (:func:`~protocol.block_cache.default_cache` when None)."""

    def __init__(self, location: str | os.PathLike, cache: BlockCache | None = None):
        remote = is_url(location)
        if remote and cache is None:
            cache = default_cache()
        self.store = open_store(location, cache)
        self.location = self.store.location
        self.path = None if remote else Path(self.location)
        self.remote = remote
        self._files: list[PointFile | None] = []
        if not remote and not self.path.is_dir():
            raise DatasetError(f"{self.path} is not a pcvr dataset directory (build one with `pcvr build`).")
        meta_where = self.store.where(META_FILE)
        try:
            raw_meta = self.store.read_whole(META_FILE)
        except StorageError as exc:
            if exc.kind != "missing":
                raise
            message = f"{self.location} has no {META_FILE}: it is not a complete pcvr dataset."
            raise (StorageError(message, "missing") if remote else DatasetError(message)) from None
        try:
            text = raw_meta.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise DatasetError(f"{meta_where} is not UTF-8 text (byte {exc.start}).") from None
        self.meta = DatasetMeta.from_json(text, where=meta_where)
        self.store.bind_cache(raw_meta)
        hier_where = self.store.where(HIERARCHY_FILE)
        try:
            raw = self.store.read_whole(HIERARCHY_FILE, cached=True)
            table = pa.ipc.open_file(pa.BufferReader(raw)).read_all()
        except StorageError as exc:
            if exc.kind != "missing":
                raise
            raise DatasetError(f"{hier_where} does not read as an Arrow file ({exc}).") from None
        except (OSError, pa.ArrowInvalid) as exc:
            raise DatasetError(f"{hier_where} does not read as an Arrow file ({exc}).") from None
        self.nodes = NodeTable.from_arrow(table, hier_where)
        self.small_file_bytes = len(raw_meta) + len(raw)  # meta.json and hierarchy.arrow
        self.damaged: dict[int, str] = {}  # point file index -> why it does not read
        opened = self._open_point_files()
        for i, f in enumerate(self.meta.point_files):
            got = opened[i]
            if isinstance(got, PointFile):
                self._files.append(got)
                continue
            self._files.append(None)
            if isinstance(got, StorageError) and got.kind in ("denied", "unreachable"):
                self.close()
                raise got
            where = self.store.where(f)
            if isinstance(got, StorageError):
                why = str(got).removeprefix(where).lstrip(": ").rstrip(".")
                self.damaged[i] = f"{where} does not read ({why})."
            elif isinstance(got, DatasetError) and where in str(got):
                self.damaged[i] = str(got)
            else:
                self.damaged[i] = f"{where} does not read ({got})."
        if not self._files:
            raise DatasetError(f"{self.location}: meta.json lists no point files.")
        if len(self.damaged) == len(self._files):
            self.close()
            raise DatasetError(f"{self.location}: none of its point files reads ({self.damaged[0]})")
        if len(self.nodes) != self.meta.node_count:
            self.close()
            raise DatasetError(
                f"{self.location}: the hierarchy has {len(self.nodes)} nodes but meta.json says {self.meta.node_count}."
            )

    def _open_point_files(self) -> list[PointFile | Exception]:
        """Every points file, or what opening it raised; a remote dataset's in parallel (two
        small requests each, served by the cache after the first open)."""

        def one(rel: str) -> PointFile | Exception:
            try:
                return _open_point_file(self.store, rel)
            except (DatasetError, OSError, pa.ArrowInvalid) as exc:
                return exc

        if not self.remote or len(self.meta.point_files) < 2:
            return [one(f) for f in self.meta.point_files]
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(max_workers=min(8, len(self.meta.point_files))) as pool:
            return list(pool.map(one, self.meta.point_files))

    @property
    def schema(self) -> pa.Schema:
        return next(f for f in self._files if f is not None).schema

    @property
    def transfer_stats(self) -> dict:
        """Requests and bytes fetched from the remote store, and blocks served by the cache."""
        return dict(self.store.stats)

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

    def point_file_where(self, fi: int) -> str:
        """Point file ``fi`` as messages name it (its path or URL)."""
        if 0 <= fi < len(self.meta.point_files):
            return self.store.where(self.meta.point_files[fi])
        return f"point file {fi}"

    def read_batch(self, node: int, columns: Sequence[str] | None = None) -> pa.RecordBatch:
        """One node's record batch: every column as stored, or ``columns`` (only their bytes read)."""
        node = int(node)
        if not 0 <= node < len(self.nodes):
            raise DatasetError(f"{self.location}: no node {node} (it has {len(self.nodes)}: 0..{len(self.nodes) - 1}).")
        fi = int(self.nodes.file[node])
        if not 0 <= fi < len(self._files):
            raise DatasetError(
                f"{self.location}: node {node} names point file {fi}, meta.json lists {len(self._files)}."
            )
        if self._files[fi] is None:
            raise DatasetError(f"node {node} is unreadable: {self.damaged[fi]}")
        return self._files[fi].read_batch(int(self.nodes.batch[node]), f"node {node}", columns)

    def read_node(self, node: int, columns: Sequence[str] | None = None) -> pa.RecordBatch:
        """One node's points; with ``columns`` only those columns' bytes are read."""
        node = int(node)
        if columns is not None and 0 <= node < len(self.nodes):
            names = self.schema.names
            missing = [c for c in columns if c not in names]
            if missing:
                raise DatasetError(f"{self.location}: no attribute {missing[0]!r} (has {', '.join(names)}).")
        batch = self.read_batch(node, columns)
        if batch.num_rows != self.nodes.own_count[node]:
            raise DatasetError(
                f"{self._files[int(self.nodes.file[node])].name}: node {node} holds {batch.num_rows} points, "
                f"the hierarchy says {int(self.nodes.own_count[node])}."
            )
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


def open_dataset(location: str | os.PathLike, cache: BlockCache | None = None) -> Dataset:
    return Dataset(location, cache)
