"""Read kpid MCAP logs, including files cut off by a crash.

The reader scans the file front to back, record by record, and never needs the summary
or footer. It stops cleanly, without raising, at the first record that is truncated
(the file ends inside it) or corrupt (invalid opcode, chunk CRC mismatch, chunk that does
not decompress or parse): everything before that point is returned. A chunk is returned
whole or not at all, so a file cut off by ``kill -9`` yields exactly the messages of its
complete chunks, a prefix of what was written. :class:`LogReadInfo` says whether the file
was complete and, if not, where and why reading stopped.

Messages come out in file order, which is the order they were written (mcap's own reader
sorts by log time instead; the two agree when each topic's log times increase).
JSON ``null`` stands for a non-finite float (see :mod:`kpid.log.channels`).

Only a file that cannot be an MCAP log at all (missing, wrong magic, a chunk compression
whose library is not installed) raises :class:`LogReadError`.
"""

from __future__ import annotations

import os
import struct
import zlib
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any, NamedTuple

import msgspec
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Footer, Header, Metadata, Schema, Statistics

from kpid.log.errors import LogReadError

MAGIC = b"\x89MCAP0\r\n"
_RECORD_HEAD = struct.Struct("<BQ")
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time


class RawMessage(NamedTuple):
    """One message as stored: topic, times [ns], sequence and the undecoded JSON bytes."""

    topic: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    data: bytes


@dataclass
class ChannelInfo:
    """A channel as declared in the file."""

    id: int
    topic: str
    message_encoding: str
    schema_name: str
    schema_encoding: str
    schema_data: bytes = field(repr=False)


@dataclass
class LogReadInfo:
    """What a scan of one file found.

    ``complete``: the footer and closing magic were read (the writer closed the file).
    ``data_complete``: the DataEnd record was reached (every message written is there, even
    if the summary after it is damaged). ``recovered``: not complete; the messages are those
    up to the last complete chunk, ``stop_offset`` / ``stop_reason`` say where and why
    reading stopped. ``records`` counts top-level MCAP records read intact, ``chunks`` the
    complete chunks, ``message_count`` the messages read (all topics), ``undecodable`` messages
    whose bytes were intact but not JSON (skipped).
    """

    path: str
    file_size: int = 0
    complete: bool = False
    data_complete: bool = False
    recovered: bool = False
    records: int = 0
    chunks: int = 0
    message_count: int = 0
    undecodable: int = 0
    stop_offset: int | None = None
    stop_reason: str | None = None
    profile: str | None = None
    library: str | None = None
    channels: dict[int, ChannelInfo] = field(default_factory=dict, repr=False)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict, repr=False)
    statistics: Statistics | None = field(default=None, repr=False)


@dataclass
class LogReadResult(LogReadInfo):
    """:class:`LogReadInfo` plus the decoded messages, ``(topic, log_time_ns, dict)`` in file order."""

    messages: list[tuple[str, int, Any]] = field(default_factory=list, repr=False)


def _opname(opcode: int) -> str:
    try:
        return Opcode(opcode).name
    except ValueError:
        return f"opcode 0x{opcode:02x}"


class _Stop(Exception):
    """Internal: stop the scan here (truncated or corrupt record)."""


class _Undecodable:
    """The codec of a channel in an encoding kpid does not read: every message counts as undecodable."""

    @staticmethod
    def decode(data: bytes) -> object:
        raise ValueError("not an encoding kpid decodes")


_UNKNOWN = _Undecodable()
_UNSEEN = object()


class LogReader:
    """Scan one MCAP file. Iterate :meth:`raw_messages` or :meth:`messages`; :attr:`info` is
    final once the iteration is exhausted (partial if you stop early)."""

    def __init__(self, path: str | os.PathLike[str]):
        self.path = Path(path)
        if not self.path.is_file():
            raise LogReadError(self.path, "no such file")
        self.info = LogReadInfo(path=str(self.path))

    # -------------------------------------------------------------- iteration

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, int, Any]]:
        """Yield ``(topic, log_time_ns, payload)`` with the payload decoded (dicts, lists, ...): JSON
        channels as JSON; kpid's CDR channels (:mod:`kpid.log.binary_channels`) into the same records
        a JSON log holds; a channel in another encoding is counted as undecodable."""
        decode = msgspec.json.decode
        codecs: dict[str, object] = {}  # topic -> None (JSON) or its DictCodec
        for m in self.raw_messages(topics):
            codec = codecs.get(m.topic, _UNSEEN)
            if codec is _UNSEEN:
                codec = codecs[m.topic] = self._codec(m.topic)
            try:
                payload = decode(m.data) if codec is None else codec.decode(m.data)
            except (msgspec.DecodeError, ValueError):
                self.info.undecodable += 1
                continue
            yield (m.topic, m.log_time_ns, payload)

    def _codec(self, topic: str):
        """How to decode ``topic``'s messages: None (JSON), a DictCodec, or :data:`_UNKNOWN`."""
        from kpid.log.binary_channels import BY_SCHEMA

        ch = next((c for c in self.info.channels.values() if c.topic == topic), None)
        if ch is None or ch.message_encoding == "json":
            return None
        if ch.message_encoding == "cdr" and ch.schema_name in BY_SCHEMA:
            return BY_SCHEMA[ch.schema_name]
        return _UNKNOWN

    def raw_messages(self, topics: Iterable[str] | None = None) -> Iterator[RawMessage]:
        """Yield every message as :class:`RawMessage` (optionally only these topics), in file order."""
        wanted = None if topics is None else set(topics)
        info = LogReadInfo(path=str(self.path))
        self.info = info
        self._schemas: dict[int, Schema] = {}
        try:
            f = open(self.path, "rb")
        except OSError as exc:
            raise LogReadError(self.path, exc.strerror or str(exc)) from exc
        with f:
            size = os.fstat(f.fileno()).st_size
            info.file_size = size
            head = f.read(len(MAGIC))
            if head != MAGIC:
                if MAGIC.startswith(head):
                    self._stop(len(head), "file ends inside the leading magic")
                    return
                raise LogReadError(self.path, "not an MCAP file (bad magic)")
            pos = len(MAGIC)
            in_summary = False
            while True:
                try:
                    if pos == size:
                        raise _Stop("file ends without a footer (writer did not close it)")
                    rec = f.read(_RECORD_HEAD.size)
                    if len(rec) < _RECORD_HEAD.size:
                        raise _Stop("truncated record header")
                    opcode, length = _RECORD_HEAD.unpack(rec)
                    if opcode == 0:
                        raise _Stop("invalid opcode 0x00 (corrupt or zero-filled data)")
                    if info.records == 0 and opcode != Opcode.HEADER:
                        raise _Stop(f"first record is {_opname(opcode)}, not HEADER")
                    left = size - pos - _RECORD_HEAD.size
                    if length > left:
                        raise _Stop(f"truncated {_opname(opcode)} record ({length} bytes, {left} left in file)")
                    body = f.read(length)
                    if len(body) < length:
                        raise _Stop(f"truncated {_opname(opcode)} record (file shrank while reading)")
                    batch = self._handle(opcode, body, in_summary)
                except _Stop as stop:
                    self._stop(pos, str(stop))
                    return
                pos += _RECORD_HEAD.size + length
                info.records += 1
                if opcode == Opcode.DATA_END:
                    in_summary = True
                    info.data_complete = True
                elif opcode == Opcode.FOOTER:
                    tail = f.read(len(MAGIC))
                    if tail != MAGIC:
                        self._stop(pos, "footer not followed by the closing magic")
                        return
                    info.complete = True
                    info.data_complete = True
                    return
                if batch:
                    for m in batch:
                        info.message_count += 1
                        if wanted is None or m.topic in wanted:
                            yield m

    # -------------------------------------------------------------- records

    def _stop(self, offset: int, reason: str) -> None:
        self.info.recovered = True
        self.info.stop_offset = offset
        self.info.stop_reason = reason

    def _handle(self, opcode: int, body: bytes, in_summary: bool) -> list[RawMessage] | None:
        info = self.info
        try:
            if opcode == Opcode.CHUNK:
                if in_summary:
                    return None
                batch = self._read_chunk(Chunk.read(ReadDataStream(BytesIO(body))))
                info.chunks += 1
                return batch
            if opcode == Opcode.MESSAGE:
                if in_summary:
                    return None
                return [self._read_message(memoryview(body), info.channels)]
            if opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
                if not in_summary:
                    self._apply_definitions([(opcode, body)], self._schemas, info.channels)
                return None
            if opcode == Opcode.HEADER:
                header = Header.read(ReadDataStream(BytesIO(body)))
                info.profile, info.library = header.profile, header.library
                return None
            if opcode == Opcode.METADATA:
                meta = Metadata.read(ReadDataStream(BytesIO(body)))
                info.metadata[meta.name] = dict(meta.metadata)
                return None
            if opcode == Opcode.STATISTICS:
                info.statistics = Statistics.read(ReadDataStream(BytesIO(body)))
                return None
            if opcode == Opcode.FOOTER:
                Footer.read(ReadDataStream(BytesIO(body)))
                return None
            return None  # indexes, attachments, DataEnd, unknown opcodes: skipped
        except _Stop:
            raise
        except Exception as exc:  # noqa: BLE001 - a record that does not parse is corrupt
            raise _Stop(f"corrupt {_opname(opcode)} record: {type(exc).__name__}: {exc}") from exc

    def _apply_definitions(
        self, defs: list[tuple[int, bytes | memoryview]], schemas: dict[int, Schema], channels: dict[int, ChannelInfo]
    ) -> None:
        for opcode, body in defs:
            stream = ReadDataStream(BytesIO(bytes(body)))
            if opcode == Opcode.SCHEMA:
                s = Schema.read(stream)
                schemas[s.id] = s
            else:
                c = Channel.read(stream)
                s = schemas.get(c.schema_id)
                if c.schema_id != 0 and s is None:
                    raise _Stop(f"channel {c.topic!r} refers to unknown schema id {c.schema_id}")
                channels[c.id] = ChannelInfo(
                    id=c.id,
                    topic=c.topic,
                    message_encoding=c.message_encoding,
                    schema_name=s.name if s else "",
                    schema_encoding=s.encoding if s else "",
                    schema_data=bytes(s.data) if s else b"",
                )

    @staticmethod
    def _read_message(body: memoryview, channels: dict[int, ChannelInfo]) -> RawMessage:
        if len(body) < _MESSAGE_HEAD.size:
            raise _Stop("MESSAGE record shorter than its fixed fields")
        ch, seq, t, pt = _MESSAGE_HEAD.unpack_from(body, 0)
        c = channels.get(ch)
        if c is None:
            raise _Stop(f"message on undeclared channel id {ch}")
        return RawMessage(c.topic, t, pt, seq, bytes(body[_MESSAGE_HEAD.size :]))

    def _read_chunk(self, chunk: Chunk) -> list[RawMessage]:
        data = _decompress(self.path, chunk)
        if len(data) != chunk.uncompressed_size:
            raise _Stop(f"chunk decompressed to {len(data)} bytes, header says {chunk.uncompressed_size}")
        if chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc:
            raise _Stop("chunk CRC mismatch")
        # Parse the whole chunk before committing anything: a chunk is all or nothing.
        schemas = dict(self._schemas)
        channels = dict(self.info.channels)
        out: list[RawMessage] = []
        view = memoryview(data)
        n = len(view)
        i = 0
        while i < n:
            if n - i < _RECORD_HEAD.size:
                raise _Stop("chunk ends inside a record header")
            opcode, length = _RECORD_HEAD.unpack_from(view, i)
            start = i + _RECORD_HEAD.size
            end = start + length
            if end > n:
                raise _Stop(f"{_opname(opcode)} record overruns its chunk")
            body = view[start:end]
            if opcode == Opcode.MESSAGE:
                out.append(self._read_message(body, channels))
            elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
                self._apply_definitions([(opcode, body)], schemas, channels)
            elif opcode == 0:
                raise _Stop("invalid opcode 0x00 inside a chunk")
            i = end
        self._schemas.update(schemas)
        self.info.channels.update(channels)
        return out


def _decompress(path: Path, chunk: Chunk) -> bytes:
    comp = chunk.compression
    if comp == "":
        return bytes(chunk.data)
    if comp == "zstd":
        try:
            import zstandard
        except ImportError:
            raise LogReadError(path, "zstd-compressed chunks need the 'zstandard' package") from None
        try:
            return zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=chunk.uncompressed_size)
        except zstandard.ZstdError as exc:
            raise _Stop(f"chunk does not decompress (zstd): {exc}") from exc
    if comp == "lz4":
        try:
            import lz4.frame
        except ImportError:
            raise LogReadError(path, "lz4-compressed chunks need the 'lz4' package") from None
        try:
            return lz4.frame.decompress(chunk.data)
        except RuntimeError as exc:
            raise _Stop(f"chunk does not decompress (lz4): {exc}") from exc
    raise _Stop(f"unsupported chunk compression {comp!r}")


# ---------------------------------------------------------------------- convenience API


def _paths(path_or_paths: str | os.PathLike[str] | Sequence[str | os.PathLike[str]]) -> list[Path]:
    if isinstance(path_or_paths, (str, os.PathLike)):
        return [Path(path_or_paths)]
    return [Path(p) for p in path_or_paths]


def read_log(
    path: str | os.PathLike[str] | Sequence[str | os.PathLike[str]],
    topics: Iterable[str] | None = None,
) -> Iterator[tuple[str, int, Any]]:
    """Yield ``(topic, log_time_ns, payload_dict)`` from one file, or from several in order
    (the parts of a rotated log), recovering truncated files. Never raises for a truncated or
    corrupt file (use :func:`read_log_with_info` to learn that it was); raises
    :class:`LogReadError` for a file that is missing or not MCAP."""
    wanted = None if topics is None else tuple(topics)
    for p in _paths(path):
        yield from LogReader(p).messages(wanted)


def read_log_with_info(path: str | os.PathLike[str], topics: Iterable[str] | None = None) -> LogReadResult:
    """Read one file into memory: its messages plus what the scan found (complete / recovered...)."""
    reader = LogReader(path)
    msgs = list(reader.messages(topics))
    result = LogReadResult(**{k: getattr(reader.info, k) for k in LogReadInfo.__dataclass_fields__})
    result.messages = msgs
    return result


def summarize(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Summary of one file without decoding payloads.

    Keys: ``path``, ``file_size``, ``complete``, ``data_complete``, ``recovered``,
    ``stop_offset``, ``stop_reason``, ``profile``, ``library``, ``chunks``, ``message_count``,
    ``start_ns``, ``end_ns`` (None when empty), ``topics`` (topic -> ``count``, ``start_ns``,
    ``end_ns``, ``schema_name``, ``schema_encoding``, ``message_encoding``; every declared
    channel, also those without messages), ``metadata`` (name -> dict) and ``dropped``
    (topic -> records the writer dropped, from its closing metadata; None if absent).
    """
    reader = LogReader(path)
    counts: dict[str, list[int]] = {}
    start = end = None
    for m in reader.raw_messages():
        c = counts.get(m.topic)
        t = m.log_time_ns
        if c is None:
            counts[m.topic] = [1, t, t]
        else:
            c[0] += 1
            c[1] = min(c[1], t)
            c[2] = max(c[2], t)
        start = t if start is None else min(start, t)
        end = t if end is None else max(end, t)
    info = reader.info
    topics: dict[str, dict[str, Any]] = {}
    for ch in info.channels.values():
        c = counts.get(ch.topic)
        topics[ch.topic] = {
            "count": c[0] if c else 0,
            "start_ns": c[1] if c else None,
            "end_ns": c[2] if c else None,
            "schema_name": ch.schema_name,
            "schema_encoding": ch.schema_encoding,
            "message_encoding": ch.message_encoding,
        }
    dropped_meta = info.metadata.get("kpid.dropped")
    return {
        "path": info.path,
        "file_size": info.file_size,
        "complete": info.complete,
        "data_complete": info.data_complete,
        "recovered": info.recovered,
        "stop_offset": info.stop_offset,
        "stop_reason": info.stop_reason,
        "profile": info.profile,
        "library": info.library,
        "chunks": info.chunks,
        "message_count": info.message_count,
        "start_ns": start,
        "end_ns": end,
        "topics": topics,
        "metadata": dict(info.metadata),
        "dropped": None if dropped_meta is None else {k: int(v) for k, v in dropped_meta.items()},
    }


__all__ = [
    "ChannelInfo",
    "LogReadInfo",
    "LogReadResult",
    "LogReader",
    "RawMessage",
    "read_log",
    "read_log_with_info",
    "summarize",
]
