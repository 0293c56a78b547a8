"""Fixed-layout CDR messages with a ROS 2 ``.msg`` schema: the log's compact binary encoding.

A :class:`CdrType` is a flat message of primitive fields and fixed-size arrays of them, then any
number of strings at the end. One message is serialised as OMG CDR (XCDR1, little-endian: the
4-byte encapsulation header ``00 01 00 00``, then each field aligned to its own size, counted
from the end of that header; fixed arrays carry no length; a string is a uint32 length that
counts its terminating NUL, the bytes, the NUL). That is the ROS 2 wire format, so an MCAP
channel with ``message_encoding="cdr"`` and a ``ros2msg`` schema (:meth:`CdrType.schema_text`)
is read by Foxglove, the ``mcap`` CLI, ``@mcap/core`` and ``mcap-ros2-support`` without kpid.

The fixed part is one ``struct`` format with the CDR padding written in (:attr:`CdrType.offsets`
gives each field's offset), so encoding a record is one ``pack`` of its values in field order.

Field types: ``float32``, ``float64``, ``int64``, ``uint32``, ``int32``, ``int16``, ``uint8``, ``bool``.
"""

from __future__ import annotations

import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

#: the encapsulation header of a little-endian plain CDR payload (what ROS 2 writes)
HEADER = b"\x00\x01\x00\x00"
MESSAGE_ENCODING = "cdr"
SCHEMA_ENCODING = "ros2msg"

#: field type -> (size and alignment in bytes, struct code)
PRIMITIVES: dict[str, tuple[int, str]] = {
    "float64": (8, "d"), "int64": (8, "q"), "float32": (4, "f"), "uint32": (4, "I"), "int32": (4, "i"),
    "int16": (2, "h"), "uint8": (1, "B"), "bool": (1, "?"),
}
_U32 = struct.Struct("<I")


@dataclass(frozen=True)
class Field:
    """One fixed field: ``name`` (lower snake case, as ROS 2 requires), ``type`` (a :data:`PRIMITIVES`
    key), ``count`` (1: a scalar; more: a fixed-size array ``type[count]``), ``doc`` (the schema's
    comment: meaning and unit)."""

    name: str
    type: str
    count: int = 1
    doc: str = ""


class CdrError(ValueError):
    """A CDR message that does not fit its type (too short, a bad header, a string without its NUL)."""


class CdrType:
    """A flat CDR message: ``fields`` (fixed part, in wire order) then ``strings`` (names).

    ``name`` is the ROS 2 type name written as the MCAP schema name (``package/msg/Type``)."""

    def __init__(self, name: str, fields: Sequence[Field], strings: Sequence[str] = (), doc: str = ""):
        self.name, self.doc = name, doc
        self.fields = tuple(fields)
        self.strings = tuple(strings)
        names = []
        #: field name -> its byte offset after the encapsulation header
        self.offsets: dict[str, int] = {}
        off = 0
        sfmt = "<"
        #: field name -> (first index, count) in the flat value tuple of :meth:`pack_values`
        self.slices: dict[str, tuple[int, int]] = {}
        n_vals = 0
        for f in self.fields:
            if f.type not in PRIMITIVES:
                raise ValueError(f"{name}.{f.name}: unknown CDR field type {f.type!r} (known: {', '.join(PRIMITIVES)})")
            if f.count < 1:
                raise ValueError(f"{name}.{f.name}: count must be >= 1, got {f.count}")
            size, code = PRIMITIVES[f.type]
            pad = -off % size
            off += pad
            sfmt += "x" * pad + (f"{f.count}{code}" if f.count > 1 else code)
            self.slices[f.name] = (n_vals, f.count)
            n_vals += f.count
            names.append(f.name)
            self.offsets[f.name] = off
            off += size * f.count
        self.n_values = n_vals
        self._struct = struct.Struct(sfmt)
        dup = {n for n in names + list(self.strings) if (names + list(self.strings)).count(n) > 1}
        if dup:
            raise ValueError(f"{name}: duplicate field names {sorted(dup)}")
        self.fixed_size = off

    # -- schema ----------------------------------------------------------------------------
    def schema_text(self) -> str:
        """The ``ros2msg`` definition (one field a line, with its meaning as a comment)."""
        lines = [f"# {line}".rstrip() for line in self.doc.splitlines()] if self.doc else []
        for f in self.fields:
            t = f.type if f.count == 1 else f"{f.type}[{f.count}]"
            lines.append(f"{t} {f.name}" + (f"  # {f.doc}" if f.doc else ""))
        lines.extend(f"string {s}" for s in self.strings)
        return "\n".join(lines) + "\n"

    # -- encode / decode ---------------------------------------------------------------------
    def pack_values(self, values: Sequence, strings: Mapping[str, str] | None = None) -> bytes:
        """One message from the fixed part's values flattened in field order (:attr:`slices`; the
        fast path from Python numbers). Raises ``struct.error``/TypeError for a value of the wrong kind."""
        return self._with_strings([HEADER, self._struct.pack(*values)], strings)

    def _with_strings(self, out: list, strings: Mapping[str, str] | None) -> bytes:
        if self.strings:
            pos = self.fixed_size
            for s in self.strings:
                b = ((strings or {}).get(s) or "").encode("utf-8", "replace") + b"\x00"
                pad = -pos % 4
                out.append(b"\x00" * pad + _U32.pack(len(b)) + b)
                pos += pad + 4 + len(b)
        return b"".join(out)

    def unpack_values(self, data: bytes | memoryview) -> tuple[tuple, dict[str, str]]:
        """(the fixed part's values flattened in field order, strings); raises :class:`CdrError`."""
        body = self._body(data)
        return self._struct.unpack_from(body, 0), self._strings(body)

    def _body(self, data: bytes | memoryview) -> memoryview:
        if len(data) < 4 + self.fixed_size:
            raise CdrError(f"{self.name}: {len(data)} bytes, the fixed part alone needs {4 + self.fixed_size}")
        if bytes(data[:2]) != HEADER[:2]:
            raise CdrError(f"{self.name}: encapsulation {bytes(data[:4]).hex()} is not little-endian plain CDR")
        return memoryview(data)[4:]

    def _strings(self, body: memoryview) -> dict[str, str]:
        out: dict[str, str] = {}
        pos = self.fixed_size
        for s in self.strings:
            pos += -pos % 4
            if pos + 4 > len(body):
                raise CdrError(f"{self.name}.{s}: message ends before the string's length")
            (n,) = _U32.unpack_from(body, pos)
            pos += 4
            if n < 1 or pos + n > len(body) or body[pos + n - 1] != 0:
                raise CdrError(f"{self.name}.{s}: string of length {n} does not fit or lacks its NUL")
            out[s] = bytes(body[pos : pos + n - 1]).decode("utf-8", "replace")
            pos += n
        return out
