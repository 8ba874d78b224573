"""The one codec between typed messages and envelopes: every message of pcvr is a frozen dataclass
registered here, :func:`envelope` and :func:`reply` wrap one for the wire, :func:`decode` turns a
received envelope back into its type.

Why one registry: :func:`decode` must find a type whichever module defined it, and a type defined
twice (in two modules, by a copy and paste) must fail at import, not shadow the other silently.

Why arrays are declared on their fields (:func:`array`): a draw list or a load request holds
thousands of node ids; on the wire they are raw little-endian bytes (no packing cost, msgpack
carries them without a copy), in the process a numpy array of the declared dtype and row width.
Senders pass any array-like, readers get a read-only view; the byte length is checked on decode.

Reading is tolerant (after the Jupyter messaging spec): unknown types decode to None, unknown
fields are ignored and missing fields with defaults are filled. What is not tolerated, because it
would raise later, inside a handler three processes away: a missing field without a default, a
field of another kind than declared (a string for a frame number), an array cut mid-element.
Each is a :class:`ProtocolError` naming the message and the field.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from protocol.envelope import STATUS_ERROR, STATUS_OK, Envelope, ProtocolError, make

REGISTRY: dict[str, type] = {}

#: the Python types a field's annotation admits (an int passes for a float, a bool for an int)
_KINDS: dict[str, tuple[type, ...]] = {
    "int": (int,),
    "float": (int, float),
    "str": (str,),
    "bytes": (bytes, bytearray, memoryview),
    "list": (list, tuple),
    "dict": (dict,),
    "bool": (bool, int),
}


@dataclass(frozen=True)
class ArraySpec:
    dtype: np.dtype
    width: int = 1  # elements per row: float64[n, 3] has width 3

    def view(self, data) -> np.ndarray:
        """A read-only array of ``data`` (wire bytes or any array-like) in this dtype and width."""
        if isinstance(data, (bytes, bytearray, memoryview)):
            size = self.dtype.itemsize * self.width
            if len(data) % size:
                raise ValueError(f"holds {len(data)} bytes, not whole {self._name()}")
            out = np.frombuffer(data, dtype=self.dtype) if len(data) else np.zeros(0, self.dtype)
        else:
            out = np.ascontiguousarray(data, dtype=self.dtype)
        out = out.reshape(-1, self.width) if self.width > 1 else out.reshape(-1)
        out.flags.writeable = False
        return out

    def _name(self) -> str:
        return f"{self.dtype.name}[n, {self.width}]" if self.width > 1 else f"{self.dtype.name}[n]"


def array(dtype, *, width: int = 1, optional: bool = False):
    """A field that holds a numpy array (raw little-endian bytes on the wire); ``optional``: an
    empty array when absent."""
    spec = ArraySpec(np.dtype(dtype).newbyteorder("<"), width)
    if optional:
        return dataclasses.field(default_factory=lambda: spec.view(b""), metadata={"array": spec})
    return dataclasses.field(metadata={"array": spec})


def array_spec(f: dataclasses.Field) -> ArraySpec | None:
    return f.metadata.get("array")


def message(cls):
    """Class decorator: a frozen dataclass registered under its ``TYPE``. Array fields are coerced
    to their declared dtype on construction, a ``check`` method runs then, and messages compare
    field by field."""
    if cls.TYPE in REGISTRY:
        raise RuntimeError(f"message type {cls.TYPE!r} defined twice")
    cls.__post_init__ = _post_init
    cls.__eq__ = _equal
    cls = dataclass(frozen=True, eq=False)(cls)
    cls._ARRAYS = tuple((f.name, array_spec(f)) for f in dataclasses.fields(cls) if array_spec(f))
    cls.__hash__ = None
    REGISTRY[cls.TYPE] = cls
    return cls


def _post_init(self) -> None:
    """Arrays to their declared dtype, then the message's own ``check`` (a request's bounds): a
    message that breaks either is a ProtocolError, at its sender or on decode."""
    for name, spec in self._ARRAYS:
        try:
            object.__setattr__(self, name, spec.view(getattr(self, name)))
        except (ValueError, TypeError) as exc:
            raise ProtocolError(f"message {self.TYPE!r}: field {name!r} {exc}.") from None
    check = getattr(self, "check", None)
    if check is not None:
        try:
            check()
        except (ValueError, TypeError) as exc:
            raise ProtocolError(str(exc)) from None


def _equal(self, other) -> bool:
    if type(other) is not type(self):
        return NotImplemented
    return all(
        np.array_equal(getattr(self, f.name), getattr(other, f.name))
        if array_spec(f)
        else getattr(self, f.name) == getattr(other, f.name)
        for f in dataclasses.fields(self)
    )


def field_names(cls) -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(cls))


def body_of(msg) -> dict[str, Any]:
    """The message's fields as the envelope's body: arrays as their raw bytes."""
    return {
        f.name: getattr(msg, f.name).tobytes() if array_spec(f) else getattr(msg, f.name)
        for f in dataclasses.fields(msg)
    }


def envelope(msg, *, sender: str, id: str = "") -> Envelope:
    return make(msg.TYPE, body_of(msg), sender=sender, id=id)


def reply(request: Envelope, msg=None, *, sender: str, error: str | None = None) -> Envelope:
    """The reply to ``request``: its id, status ok with ``msg``'s fields, or status error with one
    sentence (and no body). Without ``msg`` the type is ``<request type>_reply``."""
    mtype = msg.TYPE if msg is not None else f"{request.type}_reply"
    body = body_of(msg) if msg is not None and not error else {}
    return make(mtype, body, sender=sender, id=request.id, status=STATUS_ERROR if error else STATUS_OK, error=error)


def _kinds(f: dataclasses.Field) -> tuple[tuple[type, ...] | None, bool]:
    """The types a field admits and whether None is one of them."""
    text = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", "")
    parts = [p.strip() for p in text.split("|")]
    base = next((p for p in parts if p != "None"), "")
    return _KINDS.get(base.split("[")[0]), "None" in parts or f.default is None


def from_body(cls, body: dict[str, Any]):
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name not in body:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ProtocolError(f"message {cls.TYPE!r} lacks its field {f.name!r}.")
            continue
        value = body[f.name]
        spec = array_spec(f)
        kinds, nullable = _kinds(f)
        if spec is not None:
            if not isinstance(value, (bytes, bytearray, memoryview)):
                raise ProtocolError(
                    f"message {cls.TYPE!r}: field {f.name!r} is {type(value).__name__}, "
                    f"not the bytes of {spec._name()}."
                )
        elif kinds is not None and not (value is None and nullable) and not isinstance(value, kinds):
            raise ProtocolError(f"message {cls.TYPE!r}: field {f.name!r} is {type(value).__name__}, not {f.type}.")
        kwargs[f.name] = value
    return cls(**kwargs)


@dataclass(frozen=True)
class Failed:
    """What a reply with status error decodes to, whatever its type: the request it answers
    failed, and ``error`` is the one sentence why (the reply carries no other field)."""

    TYPE: ClassVar[str] = "failed"
    reply_type: str
    error: str


_all_registered = False


def _register_all() -> None:
    """Import every module that defines messages: a process that decodes must know every type,
    whether or not it imported the module that defines it (they import this one, so not at the top)."""
    global _all_registered
    import protocol.api  # noqa: F401
    import protocol.messages  # noqa: F401

    _all_registered = True


def decode(env: Envelope):
    """The typed message in ``env`` (:class:`Failed` for a reply with status error), or None for
    a type this process does not know (a newer peer may send more)."""
    if env.status == STATUS_ERROR:
        return Failed(env.type, env.error or "the request failed")
    if not _all_registered:
        _register_all()
    cls = REGISTRY.get(env.type)
    if cls is None:
        return None
    return from_body(cls, env.body)
