"""SPEC.md and the code must agree: message types, their fields, sockets, protocol version."""

import dataclasses
import re
from pathlib import Path

from protocol import api as A
from protocol import codec
from protocol import messages as M  # noqa: F401  (registers the runtime messages)
from protocol.addresses import SOCKETS
from protocol.envelope import PROTOCOL_VERSION, Envelope

SPEC = (Path(__file__).resolve().parents[2] / "protocol" / "SPEC.md").read_text()


def spec_rows() -> dict[str, list[tuple[str, str, str]]]:
    """message type -> its table's (field, type, unit) rows, in order."""
    out, current = {}, None
    for line in SPEC.splitlines():
        m = re.match(r"^### `([a-z_]+)`", line)
        if m:
            current = m.group(1)
            out[current] = []
            continue
        if line.startswith("## "):
            current = None
        if current:
            f = re.match(r"^\| `([a-z_0-9]+)` \|([^|]*)\|([^|]*)\|", line)
            if f:
                out[current].append(tuple(g.strip() for g in f.groups()))
    return out


def spec_messages() -> dict[str, list[str]]:
    return {t: [r[0] for r in rows] for t, rows in spec_rows().items()}


SPEC_TYPES = {
    "int": "int",
    "float": "float",
    "str": "str",
    "bool": "bool",
    "dict": "map",
    "list": "list",
    "bytes": "bytes",
    "Any": "any",
}


def test_version_matches():
    m = re.search(r"Protocol version: \*\*([0-9.]+)\*\*", SPEC)
    assert m and m.group(1) == PROTOCOL_VERSION


def test_every_message_type_is_specified_and_nothing_else():
    assert set(spec_messages()) == set(codec.REGISTRY)


def test_fields_match_in_order():
    spec = spec_messages()
    for mtype, cls in codec.REGISTRY.items():
        assert spec[mtype] == [f.name for f in dataclasses.fields(cls)], mtype


def test_field_types_and_array_dtypes_match():
    spec = spec_rows()
    for mtype, cls in codec.REGISTRY.items():
        for (name, typ, unit), f in zip(spec[mtype], dataclasses.fields(cls)):
            array = codec.array_spec(f)
            if array is not None:
                assert (typ, unit) == ("bytes", array._name()), (mtype, name)
            else:
                base = str(f.type).replace(" | None", "")
                assert typ.split(" of ")[0] == SPEC_TYPES[base], (mtype, name, typ, f.type)


def test_envelope_keys_are_specified():
    section = SPEC.split("## Envelope", 1)[1].split("## ", 1)[0]
    keys = re.findall(r"^\| `([a-z_]+)` \|", section, re.M)
    assert set(keys) == {f.name for f in dataclasses.fields(Envelope)}


def test_sockets_match():
    section = SPEC.split("## Addresses and sockets", 1)[1].split("## ", 1)[0]
    rows = re.findall(r"^\| `([a-z_]+)` \| ([A-Z]+) \| ([a-z]+) \|", section, re.M)
    assert {r[0]: (r[1], r[2]) for r in rows} == SOCKETS


def test_every_api_request_has_a_typed_reply_and_a_known_answerer():
    for r in A.REQUESTS:
        assert r.TYPE in codec.REGISTRY and f"{r.TYPE}_reply" in codec.REGISTRY, r.TYPE
        assert r.ANSWERED_BY in ("launcher", "render", "interaction"), r.TYPE
