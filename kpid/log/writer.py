"""MCAP log writer: one JSON channel per stream, chunked, compressed, indexed, crash-tolerant.

Layout of a file: magic, Header (profile ``kpid``), Metadata ``kpid.run`` (the caller's
metadata) and ``kpid.part`` (part index), then compressed Chunks, each holding messages
(the first also every Schema and Channel record) and followed by its MessageIndex
records; on close a Metadata ``kpid.dropped``, DataEnd, the summary (schemas, channels,
statistics, chunk/metadata indexes, summary offsets) and the Footer.

Crash tolerance: the writer keeps the chunk being filled in memory and hands every
finished chunk to the operating system in one ``write`` (the file is unbuffered), so a
process killed with ``kill -9`` leaves a file whose complete chunks are all on disk;
:func:`kpid.log.reader.read_log` recovers them. At most one chunk is lost: bound that
window with ``chunk_size_bytes``, ``chunk_duration_ns`` or :meth:`McapLogWriter.flush`.
``fsync=True`` also survives power loss (fsync after every chunk and on close).

The same inputs give the same bytes: nothing in a file depends on the wall clock (only
the file *name* carries the wall-clock time, taken once at creation).

Not thread-safe: one writer belongs to one thread (the logger process drains its rings
into it).
"""

from __future__ import annotations

import importlib.util
import io
import operator
import os
import struct
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import msgspec
from mcap.opcode import Opcode
from mcap.records import MessageIndex
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, IndexType, Writer

from kpid import __version__ as _KPID_VERSION
from kpid.log.cdr import HEADER as CDR_HEADER
from kpid.log.channels import ChannelRegistry, ChannelSpec, default_registry
from kpid.log.encoding import make_encoder
from kpid.log.errors import LogOpenError, LogOptionError, LogWriteError

COMPRESSIONS: dict[str, CompressionType] = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}
_COMPRESSION_MODULE = {"zstd": "zstandard", "lz4": "lz4"}

DEFAULT_CHUNK_SIZE = 1 << 20  # 1 MiB of uncompressed records per chunk
LIBRARY = f"kpid/{_KPID_VERSION}; {LIBRARY_IDENTIFIER}"
_U64 = 1 << 64
_U32 = 1 << 32


class _Sink:
    """Unbuffered file the mcap Writer writes to: every ``write`` goes straight to the OS.

    The mcap Writer buffers a chunk in memory and writes it (and then its message indexes)
    in one call each, so unbuffered writes cost a few syscalls per chunk and leave no
    finished chunk in a user-space buffer.
    """

    def __init__(self, path: Path, exclusive: bool, fsync: bool):
        self.path = path
        self._fsync = fsync
        self._f = open(path, "xb" if exclusive else "wb", buffering=0)
        self.count = 0  # bytes written
        self.writes = 0  # write calls

    def write(self, data: bytes | bytearray | memoryview) -> int:
        view = memoryview(data)
        n = len(view)
        done = 0
        while done < n:
            done += self._f.write(view[done:])
        self.count += n
        self.writes += 1
        return n

    def tell(self) -> int:
        return self.count

    def flush(self) -> None:
        if self._fsync:
            os.fsync(self._f.fileno())

    def close(self) -> None:
        if self._f.closed:
            return
        try:
            if self._fsync:
                os.fsync(self._f.fileno())
        finally:
            self._f.close()


_MESSAGE_HEAD = struct.Struct("<BQHIQQ")  # opcode, record length, channel id, sequence, log time, publish time
_MESSAGE_OP = int(Opcode.MESSAGE)


class _MessageAppender:
    """Appends Message records to an mcap ``Writer``'s open chunk: byte for byte what
    ``Writer.add_message`` writes (record, chunk message index, chunk and file statistics),
    in one packed header instead of a record object and seven stream writes.

    Built on the mcap 1.x Writer's internals; :meth:`of` returns None when they are not the
    expected ones (another mcap version), and the caller then uses ``Writer.add_message``.
    """

    __slots__ = ("_chunk", "_chunk_size", "_finalize", "_stats")

    def __init__(self, chunk, stats, chunk_size: int, finalize):
        self._chunk, self._stats, self._chunk_size, self._finalize = chunk, stats, chunk_size, finalize

    @classmethod
    def of(cls, writer: Writer) -> _MessageAppender | None:
        try:
            chunk = writer._Writer__chunk_builder  # type: ignore[attr-defined]
            stats = writer._Writer__statistics  # type: ignore[attr-defined]
            chunk_size = writer._Writer__chunk_size  # type: ignore[attr-defined]
            finalize = writer._Writer__finalize_chunk  # type: ignore[attr-defined]
            ok = (
                type(chunk_size) is int
                and isinstance(chunk.record_writer._buffer, io.BytesIO)
                and isinstance(chunk.message_indices, dict)
                and all(hasattr(chunk, a) for a in ("num_messages", "message_start_time", "message_end_time"))
                and all(hasattr(stats, a) for a in ("message_count", "message_start_time", "message_end_time",
                                                     "channel_message_counts"))
            )
        except AttributeError:
            return None
        return cls(chunk, stats, chunk_size, finalize) if ok else None

    def add(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int) -> None:
        st, cb, t = self._stats, self._chunk, log_time
        if st.message_count == 0 or t < st.message_start_time:
            st.message_start_time = t
        st.message_end_time = max(st.message_end_time, t)
        st.channel_message_counts[channel_id] += 1
        st.message_count += 1
        if cb.num_messages == 0 or t < cb.message_start_time:
            cb.message_start_time = t
        cb.message_end_time = max(cb.message_end_time, t)
        index = cb.message_indices.get(channel_id)
        if index is None:
            index = cb.message_indices[channel_id] = MessageIndex(channel_id=channel_id, records=[])
        buf = cb.record_writer._buffer  # replaced at every chunk end: look it up each time
        index.records.append((t, buf.tell()))
        cb.num_messages += 1
        buf.write(_MESSAGE_HEAD.pack(_MESSAGE_OP, 22 + len(data), channel_id, sequence, t, publish_time))
        buf.write(data)
        if buf.tell() > self._chunk_size:  # Writer.__maybe_finalize_chunk
            self._finalize()


class McapLogWriter:
    """Write kpid log records to MCAP.

    ``path_or_dir``: an existing directory (files are named
    ``<prefix>-YYYYmmdd-HHMMSS-<pid>-000.mcap``, UTC time from ``wall_time_s`` or
    ``time.time()`` at creation; if that name exists the time is advanced by a second until
    it is free), or a file path ending in ``.mcap`` in an existing directory (overwritten).
    Rotated parts are ``...-001.mcap``, ``...-002.mcap`` (``<stem>-001.mcap`` for a file
    path); each part is a complete MCAP file with all schemas and channels.

    ``chunk_size_bytes``: uncompressed bytes per chunk (the crash-loss window);
    ``compression``: ``"zstd"`` | ``"lz4"`` | ``"none"``; ``rotate_bytes``: start a new file
    once the current one holds at least this many bytes (checked after each chunk);
    ``chunk_duration_ns``: also close a chunk once it spans this much log time;
    ``channels``: the channel registry (default :func:`default_registry`; copied);
    ``metadata``: str -> str, written into every part as Metadata ``kpid.run``.

    Raises :class:`LogOpenError` (naming the path) when the file cannot be created and
    :class:`LogOptionError` for a bad option. :meth:`write` never raises.
    """

    def __init__(
        self,
        path_or_dir: str | os.PathLike[str],
        *,
        chunk_size_bytes: int = DEFAULT_CHUNK_SIZE,
        compression: str = "zstd",
        rotate_bytes: int | None = None,
        profile: str = "kpid",
        metadata: Mapping[str, str] | None = None,
        channels: ChannelRegistry | None = None,
        chunk_duration_ns: int | None = None,
        fsync: bool = False,
        wall_time_s: float | None = None,
        pid: int | None = None,
        prefix: str = "kpid",
        _fast_path: bool = True,
    ):
        if compression not in COMPRESSIONS:
            raise LogOptionError("compression", compression, "unknown compression", COMPRESSIONS)
        module = _COMPRESSION_MODULE.get(compression)
        if module is not None and importlib.util.find_spec(module) is None:
            raise LogOptionError("compression", compression, f"needs the {module!r} package, which is not installed")
        if type(chunk_size_bytes) is not int or chunk_size_bytes < 1:
            raise LogOptionError("chunk_size_bytes", chunk_size_bytes, "must be a positive integer")
        if rotate_bytes is not None and (type(rotate_bytes) is not int or rotate_bytes < 1):
            raise LogOptionError("rotate_bytes", rotate_bytes, "must be a positive integer or None")
        if chunk_duration_ns is not None and (type(chunk_duration_ns) is not int or chunk_duration_ns < 1):
            raise LogOptionError("chunk_duration_ns", chunk_duration_ns, "must be a positive integer or None")
        if not isinstance(profile, str):
            raise LogOptionError("profile", profile, "must be a string")
        meta = dict(metadata or {})
        bad = [k for k, v in meta.items() if not isinstance(k, str) or not isinstance(v, str)]
        if bad:
            raise LogOptionError("metadata", {k: meta[k] for k in bad}, "keys and values must be strings")

        self._chunk_size = chunk_size_bytes
        self._compression = COMPRESSIONS[compression]
        self._rotate_bytes = rotate_bytes
        self._chunk_duration_ns = chunk_duration_ns
        self._profile = profile
        self._metadata = meta
        self._fsync = bool(fsync)
        self._registry = (channels if channels is not None else default_registry()).copy()
        self._encoder = make_encoder()
        self._codecs: dict = {}  # topic -> DictCodec of the binary channels (kpid.log.binary_channels)

        self._written: dict[str, int] = {t: 0 for t in self._registry.topics}
        self._dropped: dict[str, int] = {t: 0 for t in self._registry.topics}
        self._drop_reasons: dict[str, str] = {}
        self._files: list[Path] = []
        self._bytes_done = 0  # bytes of finished parts
        self._error: BaseException | None = None
        self._error_path: Path | None = None
        self._closed = False
        self._close_raised = False
        self._mcap: Writer | None = None
        self._sink: _Sink | None = None
        self._channel_ids: dict[str, int] = {}
        self._chunk_t0: int | None = None
        self._fast_path = _fast_path  # False: every message through mcap's Writer.add_message (tests)

        target = Path(path_or_dir)
        if target.is_dir():
            self._dir_mode = True
            self._dir = target
            self._pid = os.getpid() if pid is None else int(pid)
            self._prefix = prefix
            t = time.time() if wall_time_s is None else float(wall_time_s)
            self._stem = self._free_stem(t)
        else:
            self._dir_mode = False
            if target.suffix != ".mcap":
                raise LogOpenError(
                    target, "no such directory (give an existing directory, or a file path ending in .mcap)"
                )
            parent = target.parent
            if not parent.is_dir():
                raise LogOpenError(target, f"directory {str(parent)!r} does not exist")
            self._dir = parent
            self._stem = target.stem
            self._first_path = target
        self._open_part(0)

    # ------------------------------------------------------------------ naming / opening

    def _stem_for(self, t: float) -> str:
        return f"{self._prefix}-{time.strftime('%Y%m%d-%H%M%S', time.gmtime(t))}-{self._pid}"

    def _free_stem(self, t: float) -> str:
        for k in range(1000):
            stem = self._stem_for(t + k)
            if not (self._dir / f"{stem}-000.mcap").exists():
                return stem
        return self._stem_for(t)  # let the exclusive open report the clash

    def _part_path(self, index: int) -> Path:
        if self._dir_mode:
            return self._dir / f"{self._stem}-{index:03d}.mcap"
        if index == 0:
            return self._first_path
        return self._dir / f"{self._stem}-{index:03d}.mcap"

    def _open_part(self, index: int) -> None:
        path = self._part_path(index)
        try:
            sink = _Sink(path, exclusive=self._dir_mode, fsync=self._fsync)
        except FileExistsError:
            raise LogOpenError(path, "file already exists") from None
        except OSError as exc:
            raise LogOpenError(path, exc.strerror or str(exc)) from exc
        try:
            writer = Writer(
                sink,
                chunk_size=self._chunk_size,
                compression=self._compression,
                index_types=IndexType.ALL,
                repeat_channels=True,
                repeat_schemas=True,
                use_chunking=True,
                use_statistics=True,
                use_summary_offsets=True,
                enable_crcs=True,
            )
            writer.start(profile=self._profile, library=LIBRARY)
            if self._metadata:
                writer.add_metadata("kpid.run", self._metadata)
            writer.add_metadata("kpid.part", {"index": str(index)})
            self._channel_ids = {}
            self._schema_ids: dict[tuple[str, bytes], int] = {}
            self._mcap = writer
            self._sink = sink
            for spec in self._registry:
                self._register_in_file(spec)
            appender = _MessageAppender.of(writer) if self._fast_path else None
            self._add_message = appender.add if appender is not None else writer.add_message
        except OSError as exc:
            sink.close()
            raise LogOpenError(path, exc.strerror or str(exc)) from exc
        self._files.append(path)
        self._part = index
        self._chunk_t0 = None

    def _register_in_file(self, spec: ChannelSpec) -> None:
        assert self._mcap is not None
        key = (spec.schema_name, spec.schema_data)
        schema_id = self._schema_ids.get(key)
        if schema_id is None:
            schema_id = self._mcap.register_schema(spec.schema_name, spec.schema_encoding, spec.schema_data)
            self._schema_ids[key] = schema_id
        self._channel_ids[spec.topic] = self._mcap.register_channel(spec.topic, spec.message_encoding, schema_id)
        if spec.codec is not None:
            self._codecs[spec.topic] = spec.codec

    # ------------------------------------------------------------------ public API

    def register_channel(self, topic: str, schema: Mapping[str, Any] | type, *, name: str | None = None) -> ChannelSpec:
        """Add a channel while writing (a JSON Schema dict or a msgspec Struct type).

        Raises :class:`kpid.log.errors.ChannelError` if the topic exists or the schema is bad.
        """
        spec = self._registry.register(topic, schema, name=name)
        self._written.setdefault(topic, 0)
        self._dropped.setdefault(topic, 0)
        if self._mcap is not None:
            try:
                self._register_in_file(spec)
            except Exception as exc:  # noqa: BLE001 - file-system failure: recorded, raised by close()
                self._fail(exc)
        return spec

    def write(
        self,
        topic: str,
        log_time_ns: int,
        payload: Mapping[str, Any] | bytes | msgspec.Struct | Any,
        publish_time_ns: int | None = None,
    ) -> bool:
        """Log one record; return True if written, False if dropped. Never raises.

        ``payload``: a dict, msgspec Struct or dataclass (JSON-encoded with numpy support; on a
        binary channel, encoded by its codec), or ``bytes`` already holding one JSON object or,
        on a binary channel, one CDR message (written as is). ``log_time_ns`` and
        ``publish_time_ns`` (default: ``log_time_ns``) are integer ns in [0, 2**64).
        A record that cannot be logged (unknown topic, bad time, payload that does not
        encode to a JSON object, writer closed or failed) is counted in
        :attr:`dropped` under its topic, with the reason in :attr:`drop_reasons`.
        """
        ch = self._channel_ids.get(topic)
        if ch is None:
            return self._drop(topic, "unknown topic" if topic not in self._registry else "writer not open")
        writer = self._mcap
        if writer is None:
            return self._drop(topic, "writer closed" if self._error is None else f"writer failed: {self._error}")
        t = log_time_ns
        if type(t) is not int:
            try:
                t = operator.index(t)
            except TypeError:
                return self._drop(topic, f"log_time_ns is not an integer: {type(log_time_ns).__name__}")
        if not 0 <= t < _U64:
            return self._drop(topic, f"log_time_ns out of range: {t}")
        if publish_time_ns is None:
            pt = t
        else:
            pt = publish_time_ns
            if type(pt) is not int:
                try:
                    pt = operator.index(pt)
                except TypeError:
                    return self._drop(topic, f"publish_time_ns is not an integer: {type(publish_time_ns).__name__}")
            if not 0 <= pt < _U64:
                return self._drop(topic, f"publish_time_ns out of range: {pt}")
        codec = self._codecs.get(topic)
        if isinstance(payload, (bytes, bytearray, memoryview)):
            data = bytes(payload)
        else:
            try:
                data = self._encoder.encode(payload) if codec is None else codec.encode(payload)
            except Exception as exc:  # noqa: BLE001 - any encoding failure drops this record only
                return self._drop(topic, f"cannot encode payload: {exc}")
        if codec is None:
            if not data.startswith(b"{"):
                return self._drop(topic, f"payload is not a JSON object ({type(payload).__name__})")
        elif not data.startswith(CDR_HEADER[:2]) or len(data) < 4 + codec.cdr.fixed_size:
            return self._drop(topic, f"payload is not a {codec.cdr.name} CDR message ({len(data)} bytes)")

        seq = self._written[topic] % _U32
        sink = self._sink
        assert sink is not None
        writes_before = sink.writes
        try:
            self._add_message(ch, t, data, pt, seq)
        except Exception as exc:  # noqa: BLE001 - file-system failure: recorded, raised by close()
            self._fail(exc)
            return self._drop(topic, f"writer failed: {exc}")
        self._written[topic] += 1

        if sink.writes != writes_before:  # a chunk (holding this message) went to disk
            self._chunk_t0 = None
            try:
                sink.flush()
            except Exception as exc:  # noqa: BLE001
                self._fail(exc)
                return True
            if self._rotate_bytes is not None and sink.count >= self._rotate_bytes:
                self._rotate()
        elif self._chunk_duration_ns is not None:
            if self._chunk_t0 is None:
                self._chunk_t0 = t
            elif t - self._chunk_t0 >= self._chunk_duration_ns:
                self.flush()
        return True

    def flush(self) -> None:
        """Close the chunk being filled (if it holds messages) and hand it to the OS (fsync if enabled).

        Call it on a timer to bound what a crash loses; each call ends a chunk, so calling it
        very often costs compression. Never raises (a failure is reported by :meth:`close`).
        """
        writer, sink = self._mcap, self._sink
        if writer is None or sink is None:
            return
        try:
            before = sink.writes
            flush = getattr(writer, "flush", None)
            if flush is not None:  # mcap >= 1.6
                flush()
            self._chunk_t0 = None
            sink.flush()
            if sink.writes != before and self._rotate_bytes is not None and sink.count >= self._rotate_bytes:
                self._rotate()
        except Exception as exc:  # noqa: BLE001
            self._fail(exc)

    def close(self) -> None:
        """Finish the current file (last chunk, summary, footer) and close it. Idempotent.

        Raises :class:`LogWriteError` (once) if writing failed at any point of the run.
        """
        if not self._closed:
            self._closed = True
            writer, sink = self._mcap, self._sink
            self._mcap = None
            if writer is not None and sink is not None:
                try:
                    dropped = {t: str(n) for t, n in self._dropped.items() if n}
                    writer.add_metadata("kpid.dropped", dropped)
                    writer.finish()
                except Exception as exc:  # noqa: BLE001
                    self._fail(exc)
                finally:
                    self._bytes_done += sink.count
                    try:
                        sink.close()
                    except Exception as exc:  # noqa: BLE001
                        self._fail(exc)
            self._sink = None
        if self._error is not None and not self._close_raised:
            self._close_raised = True
            raise LogWriteError(self._error_path, str(self._error)) from self._error

    def __enter__(self) -> McapLogWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            try:
                self.close()
            except LogWriteError:
                pass  # do not mask the exception in flight

    # ------------------------------------------------------------------ state

    @property
    def files(self) -> list[Path]:
        """Paths of the files written so far (parts in order; the last one is being written)."""
        return list(self._files)

    @property
    def path(self) -> Path:
        """The file being written (the last part)."""
        return self._files[-1]

    @property
    def dropped(self) -> dict[str, int]:
        """Per topic, records dropped (unknown topics appear once dropped)."""
        return dict(self._dropped)

    @property
    def drop_reasons(self) -> dict[str, str]:
        """Per topic, why the most recent record of that topic was dropped."""
        return dict(self._drop_reasons)

    @property
    def written(self) -> dict[str, int]:
        """Per topic, records written over the whole run (all parts)."""
        return dict(self._written)

    @property
    def bytes_written(self) -> int:
        """Bytes handed to the OS so far, over all parts."""
        return self._bytes_done + (self._sink.count if self._sink is not None else 0)

    @property
    def error(self) -> BaseException | None:
        """The file-system error that stopped the writer, or None."""
        return self._error

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def channels(self) -> ChannelRegistry:
        """The writer's channel registry (a copy of what it was given plus registrations)."""
        return self._registry.copy()

    # ------------------------------------------------------------------ internals

    def _drop(self, topic: Any, reason: str) -> bool:
        key = topic if isinstance(topic, str) else repr(topic)
        self._dropped[key] = self._dropped.get(key, 0) + 1
        self._drop_reasons[key] = reason
        return False

    def _fail(self, exc: BaseException) -> None:
        if self._error is None:
            self._error = exc
            self._error_path = self._files[-1] if self._files else None
        if self._mcap is not None:
            self._mcap = None
            if self._sink is not None:
                self._bytes_done += self._sink.count
                try:
                    self._sink.close()
                except Exception:  # noqa: BLE001
                    pass
                self._sink = None

    def _rotate(self) -> None:
        writer, sink = self._mcap, self._sink
        assert writer is not None and sink is not None
        try:
            writer.finish()
        except Exception as exc:  # noqa: BLE001
            self._fail(exc)
            return
        self._mcap = None
        self._sink = None
        self._bytes_done += sink.count
        try:
            sink.close()
        except Exception as exc:  # noqa: BLE001
            self._fail(exc)
            return
        try:
            self._open_part(self._part + 1)
        except Exception as exc:  # noqa: BLE001
            self._fail(exc.__cause__ or exc)
            self._error_path = self._part_path(self._part + 1)


__all__ = ["COMPRESSIONS", "DEFAULT_CHUNK_SIZE", "LIBRARY", "McapLogWriter"]
