"""The machinery every pcvr message shares: the one type registry, the ``@message`` decorator,
envelope packing and tolerant decoding, and the helpers for array fields.

Why one registry for all message modules: :func:`decode` must find a type whichever module
defined it, and a type defined twice (in two modules, by a copy and paste) must fail at import,
not shadow the other silently. ``protocol.messages_runtime`` and ``protocol.messages_api`` define
their classes with :func:`message` from here; ``protocol.messages`` re-exports everything.

Reading is tolerant: :func:`decode` ignores unknown types (returns None) and unknown fields, and
fills missing fields that have defaults; a missing field without a default is a ProtocolError.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from protocol.envelope import Envelope, ProtocolError, make

REGISTRY: dict[str, type] = {}


def message(cls):
    """Class decorator: frozen dataclass registered under its ``TYPE``."""
    cls = dataclass(frozen=True)(cls)
    if cls.TYPE in REGISTRY:
        raise RuntimeError(f"message type {cls.TYPE!r} defined twice")
    REGISTRY[cls.TYPE] = cls
    return cls


def field_names(cls) -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(cls))


def body_of(msg) -> dict[str, Any]:
    return {f.name: getattr(msg, f.name) for f in dataclasses.fields(msg)}


def envelope(msg, *, sender: str = "", id: str = "") -> Envelope:
    return make(msg.TYPE, body_of(msg), sender=sender, id=id)


def from_body(cls, body: dict[str, Any]):
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name in body:
            kwargs[f.name] = body[f.name]
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ProtocolError(f"message {cls.TYPE!r} lacks its field {f.name!r}.")
    return cls(**kwargs)


def decode(env: Envelope):
    """The typed message in ``env``, or None for a type this process does not know."""
    cls = REGISTRY.get(env.type)
    if cls is None:
        return None
    return from_body(cls, env.body)


def arr(data: bytes, dtype) -> np.ndarray:
    """A read-only numpy view of an array field."""
    return np.frombuffer(data, dtype=dtype) if data else np.zeros(0, dtype=dtype)


def node_keys(clouds: np.ndarray, nodes: np.ndarray) -> np.ndarray:
    """(cloud, node) pairs as one uint64 per node: cloud in the high 32 bits."""
    return (np.asarray(clouds, np.uint64) << np.uint64(32)) | np.asarray(nodes, np.uint64)


def split_keys(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    keys = np.asarray(keys, np.uint64)
    return (keys >> np.uint64(32)).astype(np.int32), (keys & np.uint64(0xFFFFFFFF)).astype(np.int32)

