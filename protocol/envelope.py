"""One envelope for every message between pcvr's processes (after the Jupyter messaging spec).

Every message, hot or not, travels as an :class:`Envelope`: its ``type``, the protocol version
``v`` it was written under, the ``sender`` (service name), a ``ts`` from the system-wide monotonic
clock (``time.monotonic()`` is CLOCK_MONOTONIC on Linux, so timestamps of different processes on
one machine compare directly: that is how latencies are measured), a request ``id`` and, for
replies, ``status`` (``ok`` | ``error``) with an ``error`` sentence. The message's own fields sit
in ``body``.

Why one envelope: dispatch, logging, latency measurement and version checks are written once.
Why tolerant: a reader ignores types it does not know and fields it does not expect, so a newer
minor version can add both without breaking older peers; only a different *major* version is
refused, with a sentence that names both versions.

Two encodings of the same envelope: msgpack on the internal sockets (hot messages carry numpy
arrays as raw bytes, no JSON parsing at 90 Hz) and JSON on the public socket API.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from typing import Any

import msgpack

PROTOCOL_VERSION = "1.1"
PROTOCOL_MAJOR = PROTOCOL_VERSION.split(".")[0]

STATUS_OK = "ok"
STATUS_ERROR = "error"


class ProtocolError(ValueError):
    """A message this process cannot accept (bad bytes, wrong major version, missing field)."""


@dataclass(frozen=True)
class Envelope:
    type: str
    body: dict[str, Any] = field(default_factory=dict)
    sender: str = ""
    ts: float = 0.0
    id: str = ""
    v: str = PROTOCOL_VERSION
    status: str | None = None  # replies only: ok | error
    error: str | None = None  # replies with status error: one sentence

    @property
    def ok(self) -> bool:
        return self.status != STATUS_ERROR

    def to_dict(self) -> dict[str, Any]:
        d = {"type": self.type, "v": self.v, "sender": self.sender, "ts": self.ts, "id": self.id, "body": self.body}
        if self.status is not None:
            d["status"] = self.status
        if self.error is not None:
            d["error"] = self.error
        return d

    @classmethod
    def from_dict(cls, raw: Any) -> Envelope:
        if not isinstance(raw, dict):
            raise ProtocolError("a message must be a map/object with at least a 'type' field.")
        mtype = raw.get("type")
        if not isinstance(mtype, str) or not mtype:
            raise ProtocolError("a message must have a non-empty string 'type' field.")
        v = str(raw.get("v", PROTOCOL_VERSION))
        if v.split(".")[0] != PROTOCOL_MAJOR:
            raise ProtocolError(
                f"message {mtype!r} speaks pcvr protocol {v}, this process speaks {PROTOCOL_VERSION} "
                f"(major versions must match)."
            )
        body = raw.get("body", {})
        if body is None:
            body = {}
        if not isinstance(body, dict):
            raise ProtocolError(f"message {mtype!r}: 'body' must be a map/object.")
        ts = raw.get("ts", 0.0)
        return cls(
            type=mtype,
            body=body,
            sender=str(raw.get("sender", "")),
            ts=float(ts) if isinstance(ts, (int, float)) else 0.0,
            id=str(raw.get("id", "") or ""),
            v=v,
            status=raw.get("status"),
            error=raw.get("error"),
        )


def make(
    mtype: str,
    body: dict[str, Any] | None = None,
    *,
    sender: str = "",
    id: str = "",
    status: str | None = None,
    error: str | None = None,
) -> Envelope:
    return Envelope(type=mtype, body=body or {}, sender=sender, ts=time.monotonic(), id=id, status=status, error=error)


# ---- msgpack (internal sockets) ----------------------------------------------------------------


def pack(env: Envelope) -> bytes:
    return msgpack.packb(env.to_dict(), use_bin_type=True)


def unpack(data: bytes) -> Envelope:
    try:
        raw = msgpack.unpackb(data, raw=False, strict_map_key=False)
    except Exception as exc:  # msgpack raises several unrelated types
        raise ProtocolError(f"not a msgpack message ({exc.__class__.__name__}).") from None
    return Envelope.from_dict(raw)


# ---- JSON (public socket API) ------------------------------------------------------------------


def _jsonable(value: Any) -> Any:
    """NaN/inf are not JSON: the API writes them as null; bytes are not JSON either."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (bytes, bytearray, memoryview)):
        raise ProtocolError("binary fields cannot travel on the JSON API (encode them as base64).")
    if hasattr(value, "item") and callable(value.item):  # numpy scalars
        return _jsonable(value.item())
    return value


def to_json(env: Envelope) -> bytes:
    return json.dumps(_jsonable(env.to_dict()), allow_nan=False).encode()


def from_json(data: bytes) -> Envelope:
    try:
        raw = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ProtocolError(f"not a JSON message ({exc}).") from None
    return Envelope.from_dict(raw)
