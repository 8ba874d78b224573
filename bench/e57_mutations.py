"""E57 files (ASTM E2807) as the fuzzer damages them: header fields, the XML section, the binary
sections, each with the page checksums made good again, or raw bytes without.

Why structure-aware: an E57 file is 1024-byte pages, each 1020 bytes of payload and a CRC-32C
(big-endian), and libE57Format verifies every page it reads. A flipped byte therefore only ever
reaches the checksum test; to probe the XML parser, the compressed-vector reader and the header
checks, a mutation works on the *logical* stream (the pages' payloads, concatenated) and the
file is paged again with fresh checksums. The 48-byte header opens page 0: signature
``ASTM-E57``, major and minor version (uint32), physical file length, XML physical offset, XML
logical length and page size (uint64, little-endian). Offsets inside the XML (``fileOffset``) are
physical.
"""

from __future__ import annotations

import re
import struct

PAGE = 1024
PAYLOAD = 1020
HEADER_BYTES = 48
HEADER_FORMAT = "<8sIIQQQQ"

#: name -> (byte offset, struct format) of the header's fields
HEADER_FIELDS = {
    "major": (8, "<I"),
    "minor": (12, "<I"),
    "file_length": (16, "<Q"),
    "xml_offset": (24, "<Q"),
    "xml_length": (32, "<Q"),
    "page_size": (40, "<Q"),
}


def _crc_table() -> tuple[int, ...]:
    table = []
    for i in range(256):
        c = i
        for _ in range(8):
            c = (c >> 1) ^ 0x82F63B78 if c & 1 else c >> 1
        table.append(c)
    return tuple(table)


_CRC = _crc_table()


def crc32c(data: bytes) -> int:
    """CRC-32C (Castagnoli), the checksum of E57 pages."""
    c = 0xFFFFFFFF
    table = _CRC
    for b in data:
        c = table[(c ^ b) & 0xFF] ^ (c >> 8)
    return c ^ 0xFFFFFFFF


def logical(data: bytes) -> bytes:
    """The pages' payloads, concatenated (a cut last page counts for what it holds)."""
    return b"".join(data[i : i + PAYLOAD] for i in range(0, len(data), PAGE))


def paged(stream: bytes) -> bytes:
    """A logical stream as whole pages, each with its checksum."""
    out = bytearray()
    for i in range(0, max(len(stream), 1), PAYLOAD):
        page = stream[i : i + PAYLOAD].ljust(PAYLOAD, b"\0")
        out += page + struct.pack(">I", crc32c(page))
    return bytes(out)


def to_logical(physical: int) -> int:
    return (physical // PAGE) * PAYLOAD + physical % PAGE


def header(data: bytes) -> dict[str, int]:
    return {k: struct.unpack_from(fmt, data, at)[0] for k, (at, fmt) in HEADER_FIELDS.items()}


def xml_span(stream: bytes) -> tuple[int, int]:
    """(logical start, length) of the XML section of a logical stream."""
    h = header(stream)
    return to_logical(h["xml_offset"]), h["xml_length"]


#: values an XML number or attribute is set to (strings: the parser sees them as written)
XML_VALUES = [
    "0",
    "-1",
    "1",
    "48",
    "1023",
    "1024",
    "2147483647",
    "2147483648",
    "4294967296",
    "9223372036854775807",
    "-9223372036854775808",
    "18446744073709551616",
    "1e308",
    "-1e308",
    "nan",
    "inf",
    "",
    "x",
    "1.5",
    "0x10",
]
XML_TYPES = ["Structure", "Vector", "CompressedVector", "Integer", "ScaledInteger", "Float", "String", "Blob", "x"]
_NUMBER = re.compile(rb'(?<=>)[^<>]*(?=</)|(?<==")[^"]*(?=")')
_TYPE = re.compile(rb'(?<=type=")[A-Za-z]*(?=")')
_ELEMENT = re.compile(rb"^[ \t]*<[^/!?][^\n]*\n", re.M)


def mutate_xml(xml: bytes, op) -> bytes:
    """One structured change of the XML text: a value, a node type, an element line dropped."""
    kind, k, arg = op
    if kind == "value":
        spans = [m.span() for m in _NUMBER.finditer(xml)]
    elif kind == "type":
        spans = [m.span() for m in _TYPE.finditer(xml)]
    else:  # "drop": a whole element line (an opening tag, or a leaf with its value)
        spans = [m.span() for m in _ELEMENT.finditer(xml)]
        arg = ""
    if not spans:
        return xml
    a, b = spans[k % len(spans)]
    return xml[:a] + arg.encode() + xml[b:]


#: name -> (offset, struct format) in a compressed vector's binary section: its 32-byte section
#: header (``section_*``, at the XML's ``fileOffset``) or its first data packet's header (``packet_*``,
#: at the section's data offset: type, flags, logical length - 1, bytestream count, buffer lengths)
SECTION_FIELDS = {
    "section_id": (0, "<B"),
    "section_length": (8, "<Q"),
    "section_data_offset": (16, "<Q"),
    "section_index_offset": (24, "<Q"),
    "packet_type": (0, "<B"),
    "packet_flags": (1, "<B"),
    "packet_length": (2, "<H"),
    "packet_streams": (4, "<H"),
    "packet_buffer_0": (6, "<H"),
    "packet_buffer_1": (8, "<H"),
    "packet_buffer_2": (10, "<H"),
}
_FILE_OFFSET = re.compile(rb'fileOffset="([0-9]+)"')


def set_section_field(stream: bytearray, scan: int, name: str, value: int) -> None:
    """Set one field of scan ``scan``'s binary section (modulo the scans); a field the stream does
    not hold (an offset an earlier op broke) is left alone."""
    start, length = xml_span(stream)
    offsets = [int(m.group(1)) for m in _FILE_OFFSET.finditer(bytes(stream[start : start + length]))]
    if not offsets:
        return
    at = to_logical(offsets[scan % len(offsets)])
    if name.startswith("packet_"):
        if at + 24 > len(stream):
            return
        at = to_logical(struct.unpack_from("<Q", stream, at + 16)[0])
    off, fmt = SECTION_FIELDS[name]
    size = struct.calcsize(fmt)
    if 0 <= at + off and at + off + size <= len(stream):
        struct.pack_into(fmt, stream, at + off, value % (1 << (8 * size)))


def mutate(data: bytes, ops, apply_bytes) -> bytes:
    """Apply ``ops`` to an E57 file (``apply_bytes``: bench.fuzz's byte operations):

    * ``("xml", (kind, k, value))``: :func:`mutate_xml`, the XML written back in place (it is the
      file's tail) with the header's XML length and file length updated;
    * ``("xml-bytes", byte_ops)``: byte operations on the XML text, the same way;
    * ``("binary", byte_ops)``: length-keeping byte operations on the binary sections;
    * ``("section", (scan, field, value))``: :func:`set_section_field`;
    * ``("header", (field, value))``: one header field set (after the above, so it stands);
    * ``("raw", byte_ops)``: byte operations on the paged file, checksums left as they fall.
    """
    stream = bytearray(logical(data))
    raw = []
    fields = []
    for kind, arg in ops:
        if kind in ("xml", "xml-bytes"):
            start, length = xml_span(stream)
            if start > len(stream):
                continue
            xml = bytes(stream[start : start + length])
            xml = mutate_xml(xml, arg) if kind == "xml" else apply_bytes(xml, arg)
            stream = stream[:start] + xml
            struct.pack_into("<Q", stream, 32, len(xml))
            struct.pack_into("<Q", stream, 16, len(paged(bytes(stream))))
        elif kind == "binary":
            start, _ = xml_span(stream)
            end = min(start, len(stream))
            if end > HEADER_BYTES:
                keep = [op for op in arg if op[0] in ("flip", "set")]
                stream[HEADER_BYTES:end] = apply_bytes(bytes(stream[HEADER_BYTES:end]), keep)
        elif kind == "section":
            set_section_field(stream, *arg)
        elif kind == "header":
            fields.append(arg)
        else:
            raw.extend(arg)
    for name, value in fields:
        at, fmt = HEADER_FIELDS[name]
        struct.pack_into(fmt, stream, at, value)
    out = paged(bytes(stream))
    return apply_bytes(out, raw) if raw else out
