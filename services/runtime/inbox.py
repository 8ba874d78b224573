"""Received envelopes -> typed messages, skipping the malformed ones: one bad message never stops a service.

:func:`protocol.messages.decode` raises ProtocolError for a missing field, and a field of the wrong
kind (a string for a frame number, an array whose byte length is no multiple of its element size)
would raise later, in the handler (``M.arr`` raises ValueError), and take the whole loop down. So
every service loop reads its sockets through :func:`decoded`: a message is yielded only when it
decodes, its fields have the kinds the message declares (``int``, ``float``, ``str``, ``bytes``,
``list``, ``dict``, ``bool``; an int passes for a float, None only where declared or the default)
and its array fields have whole elements; each skipped one is one warning line with its type and
sender. Unknown types are skipped silently (``decode`` returns None
for them: a newer peer may send more).
"""
from __future__ import annotations

import dataclasses
import logging
from typing import Iterable, Iterator

import numpy as np

from protocol import messages as M
from protocol.envelope import Envelope

#: message type -> {bytes field: element dtype} (protocol/SPEC.md, the field comments of protocol.messages)
ARRAY_FIELDS: dict[str, dict[str, type]] = {
    "load_request": {"clouds": np.int32, "nodes": np.int32},
    "resident": {"keys": np.uint64, "stale": np.uint64},
    "draw_list": {"clouds": np.int32, "nodes": np.int32, "sizes": np.float32},
}

_KINDS: dict[str, tuple[type, ...]] = {
    "int": (int,), "float": (int, float), "str": (str,), "bytes": (bytes, bytearray, memoryview),
    "list": (list, tuple), "dict": (dict,), "bool": (bool, int),
}


def check(msg) -> None:
    """Raise ValueError when a field of ``msg`` is not of its declared kind or an array is cut."""
    for f in dataclasses.fields(msg):
        parts = [p.strip() for p in str(f.type if isinstance(f.type, str) else getattr(f.type, "__name__", "")).split("|")]
        kinds = _KINDS.get(next((p for p in parts if p != "None"), ""))
        v = getattr(msg, f.name)
        if kinds is None or (v is None and ("None" in parts or f.default is None)):
            continue
        if not isinstance(v, kinds):          # (a bool passes as an int: True is 1 to every reader)
            raise ValueError(f"field {f.name!r} is {type(v).__name__}, not {f.type}")
    for name, dtype in ARRAY_FIELDS.get(msg.TYPE, {}).items():
        data = getattr(msg, name, b"")
        if data and len(data) % np.dtype(dtype).itemsize:
            raise ValueError(f"field {name!r} holds {len(data)} bytes, not whole {np.dtype(dtype).name}")


def decoded(envs: Iterable[Envelope], log: logging.Logger) -> Iterator[tuple[Envelope, object]]:
    """``(envelope, message)`` for each envelope that decodes to a well-formed known message."""
    for env in envs:
        try:
            msg = M.decode(env)
            if msg is None:
                continue
            check(msg)
        except (ValueError, TypeError) as exc:      # ProtocolError is a ValueError
            log.warning("skipped a malformed %r message from %s: %s", env.type, env.sender or "?", exc)
            continue
        yield env, msg
