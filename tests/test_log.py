"""MCAP logging: round trip, standard-reader validity, schemas, rotation, crash recovery, bad input."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import msgspec
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.records import Chunk, Message

jsonschema = pytest.importorskip("jsonschema")

from kpid.errors import KpidError  # noqa: E402
from kpid.kernel.types import Theta  # noqa: E402
from kpid.log import (  # noqa: E402
    EVENTS,
    LOOP_TIMING,
    LOWCMD,
    LOWSTATE,
    REFERENCE_LEFT,
    REFERENCE_RIGHT,
    THETA,
    TOPICS,
    WRENCH_ESTIMATE,
    WRENCH_GROUND_TRUTH,
    ChannelError,
    LogOpenError,
    LogOptionError,
    LogReadError,
    LogWriteError,
    McapLogWriter,
    default_registry,
    read_log,
    read_log_with_info,
    summarize,
)

REPO = Path(__file__).resolve().parents[1]
EXPECTED_TOPICS = (
    "/lowstate",
    "/lowcmd",
    "/reference/left",
    "/reference/right",
    "/theta",
    "/wrench_estimate",
    "/wrench_ground_truth",
    "/contract",
    "/events",
    "/loop_timing",
    "/interaction_state",
    "/adaptation",
)


# ---------------------------------------------------------------------------- helpers


def _records(n_ticks: int, seed: int = 0) -> list[tuple[str, int, object]]:
    """A deterministic multi-channel stream: (topic, log_time_ns, payload), numpy inside."""
    rng = np.random.default_rng(seed)
    out: list[tuple[str, int, object]] = []
    for k in range(n_ticks):
        t = k * 2_000_000  # 500 Hz
        out.append(
            (
                LOWSTATE,
                t,
                {
                    "tick": k,
                    "q": rng.normal(size=29),
                    "dq": rng.normal(size=29),
                    "tau_est": rng.normal(size=29),
                    "imu": {"quat_wxyz": np.array([1.0, 0.0, 0.0, 0.0]), "gyro_rad_s": rng.normal(size=3)},
                },
            )
        )
        out.append(
            (
                LOWCMD,
                t + 1000,
                {
                    "q": np.zeros(29),
                    "dq": np.zeros(29),
                    "tau": rng.normal(size=29),
                    "kp": np.zeros(29),
                    "kd": np.full(29, 2.0),
                    "clamped": np.zeros(29, dtype=bool),
                    "mode": np.ones(29, dtype=np.int64),
                },
            )
        )
        if k % 5 == 0:
            out.append((WRENCH_ESTIMATE, t, {"left": rng.normal(size=6), "right": rng.normal(size=6)}))
            out.append((WRENCH_GROUND_TRUTH, t, {"left": rng.normal(size=6), "right": rng.normal(size=6)}))
            out.append((REFERENCE_LEFT, t, {"hand": "left", "pos_m": rng.normal(size=3), "quat_wxyz": [1.0, 0, 0, 0]}))
            out.append((REFERENCE_RIGHT, t, {"hand": "right", "pos_m": rng.normal(size=3), "quat_wxyz": [1.0, 0, 0, 0]}))
        if k % 10 == 0:
            K = np.diag(rng.uniform(30, 1000, size=6))
            theta = Theta(K, 2 * np.sqrt(K), rho=float(rng.uniform(0.2, 1)), feedforward=np.zeros(6))
            out.append((THETA, t, {"left": theta, "right": theta.copy()}))
            out.append(
                (LOOP_TIMING, t, {"loop": "impedance", "tick": k, "duration_ns": np.int64(150_000), "slack_ns": -5, "missed": 0})
            )
        if k % 50 == 0:
            out.append((EVENTS, t, {"kind": "applied", "t_ns": t, "contract_id": "c-1", "reason": "", "detail": {"k": k}}))
    return out


_BINARY = (LOWSTATE, LOWCMD, "/reference/left", "/reference/right")


def _f32(x: object) -> object:
    if isinstance(x, dict):
        return {k: _f32(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_f32(v) for v in x]
    return float(np.float32(x)) if isinstance(x, float) else x


def _normalise(payload: object, topic: str = "") -> object:
    """What a payload reads back as: JSON round trip of msgspec's encoding (numpy -> lists); on the
    500 Hz channels (CDR) every float rounded to float32, their wire precision."""
    from kpid.log import encode_payload

    d = json.loads(encode_payload(payload))
    return _f32(d) if topic in _BINARY else d


def _write(path, records, **kw) -> McapLogWriter:
    with McapLogWriter(path, **kw) as w:
        for topic, t, p in records:
            assert w.write(topic, t, p)
    return w


def _chunk_table(path: Path) -> list[tuple[int, int]]:
    """(end offset, message count) of each chunk of a complete file, computed with mcap's own reader."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    ends = [ci.chunk_start_offset + ci.chunk_length for ci in summary.chunk_indexes]
    counts = []
    with open(path, "rb") as f:
        for rec in StreamReader(f, emit_chunks=True).records:
            if isinstance(rec, Chunk):
                counts.append(sum(isinstance(r, Message) for r in breakup_chunk(rec)))
    assert len(ends) == len(counts)
    return list(zip(ends, counts))


def _expected_prefix(table: list[tuple[int, int]], cut: int) -> int:
    return sum(n for end, n in table if end <= cut)


# ---------------------------------------------------------------------------- channels


def test_default_registry_holds_exactly_kpids_topics_with_valid_jsonschemas():
    """The 12 public topic names are registered, in order, each with a valid JSON Schema of an object
    (of the record as read); the 500 Hz ones are CDR channels with a ros2msg schema, unless asked for JSON."""
    for high_rate in ("cdr", "json"):
        reg = default_registry(high_rate)
        assert TOPICS == EXPECTED_TOPICS
        assert reg.topics == EXPECTED_TOPICS
        for spec in reg:
            jsonschema.Draft202012Validator.check_schema(spec.schema)
            assert spec.schema["type"] == "object"
            if spec.topic in ("/lowstate", "/lowcmd", "/reference/left", "/reference/right") and high_rate == "cdr":
                assert (spec.message_encoding, spec.schema_encoding) == ("cdr", "ros2msg")
                assert spec.schema_data.decode() == spec.codec.cdr.schema_text()
            else:
                assert (spec.message_encoding, spec.schema_encoding, spec.codec) == ("json", "jsonschema", None)
                assert json.loads(spec.schema_data) == spec.schema
    with pytest.raises(ChannelError, match="high_rate"):
        default_registry("protobuf")


def test_registry_rejects_duplicate_topic_and_non_object_schema():
    """Re-registering a topic needs replace=True; a schema must describe an object."""
    reg = default_registry()
    with pytest.raises(ChannelError) as e:
        reg.register(LOWSTATE, {"type": "object"})
    assert e.value.topic == LOWSTATE
    reg.register(LOWSTATE, {"type": "object", "title": "Mine"}, replace=True)
    assert reg[LOWSTATE].schema_name == "Mine"
    with pytest.raises(ChannelError):
        reg.register("/x", {"type": "array"})
    with pytest.raises(ChannelError):
        reg.register("", {"type": "object"})
    with pytest.raises(ChannelError):
        reg["/not/there"]


# ---------------------------------------------------------------------------- round trip


def test_roundtrip_values_order_and_log_times(tmp_path):
    """Messages read back equal (values after JSON normalisation), in write order, with their log times."""
    recs = _records(120)
    path = tmp_path / "run.mcap"
    w = _write(path, recs, chunk_size_bytes=8 * 1024)
    assert w.files == [path]
    assert sum(w.written.values()) == len(recs) and not any(w.dropped.values())
    got = list(read_log(path))
    expected = [(topic, t, _normalise(p, topic)) for topic, t, p in recs]
    assert got == expected
    # per-topic filter keeps order and times
    only = list(read_log(path, topics=[THETA, EVENTS]))
    assert only == [e for e in expected if e[0] in (THETA, EVENTS)]
    assert only and isinstance(only[0][2]["left"]["stiffness"], list)


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_each_compression_roundtrips_and_is_read_by_mcap(tmp_path, compression):
    """zstd, lz4 and uncompressed chunks all round-trip through kpid's reader and mcap's."""
    recs = _records(40)
    path = tmp_path / f"{compression}.mcap"
    _write(path, recs, chunk_size_bytes=4096, compression=compression)
    assert [(t, ts) for t, ts, _ in read_log(path)] == [(t, ts) for t, ts, _ in recs]
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert sum(1 for _ in reader.iter_messages()) == len(recs)
        want = "" if compression == "none" else compression
        assert {ci.compression for ci in reader.get_summary().chunk_indexes} == {want}


def test_file_is_valid_for_mcaps_reader_with_summary_and_jsonschema_messages(tmp_path):
    """mcap's standard reader reads every message; summary, statistics, chunk and message indexes are
    present; schemas are jsonschema, messages json, and each message validates against its channel's schema."""
    recs = _records(150)
    path = tmp_path / "run.mcap"
    _write(path, recs, chunk_size_bytes=16 * 1024, metadata={"task": "unit-test"})
    with open(path, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        assert header.profile == "kpid"
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == len(recs)
        assert summary.statistics.chunk_count == len(summary.chunk_indexes) > 1
        assert all(ci.message_index_offsets for ci in summary.chunk_indexes)
        assert all(ci.compression == "zstd" for ci in summary.chunk_indexes)
        assert {c.topic for c in summary.channels.values()} == set(EXPECTED_TOPICS)
        validators = {}
        reg = default_registry()
        for cid, ch in summary.channels.items():
            schema = summary.schemas[ch.schema_id]
            if ch.topic in _BINARY:  # CDR with a ROS 2 .msg schema; the records it decodes to follow the JSON Schema
                assert schema.encoding == "ros2msg" and ch.message_encoding == "cdr"
                validators[ch.topic] = jsonschema.Draft202012Validator(reg[ch.topic].schema)
                continue
            assert schema.encoding == "jsonschema" and ch.message_encoding == "json"
            validators[ch.topic] = jsonschema.Draft202012Validator(json.loads(schema.data))
        n = 0
        per_topic: dict[str, list[int]] = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            codec = reg[channel.topic].codec
            validators[channel.topic].validate(json.loads(message.data) if codec is None else codec.decode(message.data))
            per_topic.setdefault(channel.topic, []).append(message.log_time)
            n += 1
        assert n == len(recs)
        for topic, times in per_topic.items():
            assert times == [t for tp, t, _ in recs if tp == topic]
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert meta["kpid.run"] == {"task": "unit-test"}


def test_schema_validation_catches_a_wrong_record(tmp_path):
    """The shipped schemas are not vacuous: a LowState with 28 joints fails validation."""
    schema = default_registry()[LOWSTATE].schema
    jsonschema.validate({"q": [0.0] * 29, "dq": [0.0] * 29, "tau_est": [0.0] * 29}, schema)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({"q": [0.0] * 28, "dq": [0.0] * 29, "tau_est": [0.0] * 29}, schema)


def test_a_log_from_before_motor_temperatures_still_reads_and_validates(tmp_path):
    """/lowstate records without `temperature_c` / `motor_status_bits` (logs written before kpid had them)
    read back beside new ones that carry them; both satisfy the /lowstate schema (null = unknown)."""
    from kpid.backend.lowlevel import LowState
    from kpid.runtime.records import lowstate_record

    old = {"tick": 1, "q": [0.0] * 29, "dq": [0.0] * 29, "ddq": [0.0] * 29, "tau_est": [0.0] * 29,
           "imu": {"quat_wxyz": [1.0, 0.0, 0.0, 0.0]}, "mode_machine": 5}
    s = LowState(tick=2)
    s.temperature_c[:] = 25.0 + np.arange(29)
    s.temperature_c[0] = np.nan
    s.motor_status_bits[25] = 0x200
    new = lowstate_record(s)
    assert new["temperature_c"][0] is None and new["temperature_c"][28] == 53.0 and new["motor_status_bits"][25] == 0x200
    path = tmp_path / "mixed.mcap"
    with McapLogWriter(path) as w:
        assert w.write(LOWSTATE, 1, old) and w.write(LOWSTATE, 2, new)
    got = [data for _t, _ts, data in read_log(path)]
    assert "temperature_c" not in got[0] and got[1]["temperature_c"][1:3] == [26.0, 27.0]
    schema = default_registry()[LOWSTATE].schema
    for rec in got:
        jsonschema.validate(rec, schema)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({**new, "temperature_c": [25.0] * 28}, schema)


class _Probe(msgspec.Struct):
    name: str
    values: list[float]
    ok: bool = True


def test_caller_registers_an_extra_channel_from_a_msgspec_struct(tmp_path):
    """An extra channel registered with a Struct type gets msgspec's JSON Schema; Struct payloads validate."""
    path = tmp_path / "extra.mcap"
    with McapLogWriter(path) as w:
        w.register_channel("/probe", _Probe)
        assert w.write("/probe", 10, _Probe(name="a", values=[1.0, 2.5]))
        assert w.write("/probe", 20, {"name": "b", "values": np.array([3.0])})
        with pytest.raises(ChannelError):
            w.register_channel("/probe", _Probe)
    with open(path, "rb") as f:
        reader = make_reader(f)
        msgs = [(s, m) for s, c, m in reader.iter_messages() if c.topic == "/probe"]
    assert len(msgs) == 2
    for schema, m in msgs:
        assert schema.encoding == "jsonschema"
        jsonschema.validate(json.loads(m.data), json.loads(schema.data))
    assert [p for _, _, p in read_log(path, ["/probe"])] == [
        {"name": "a", "values": [1.0, 2.5], "ok": True},
        {"name": "b", "values": [3.0]},
    ]


def test_non_finite_floats_are_logged_as_null(tmp_path):
    """JSON has no NaN: a NaN or inf is written as null (the numeric schemas allow null)."""
    path = tmp_path / "nan.mcap"
    with McapLogWriter(path) as w:
        w.write(WRENCH_ESTIMATE, 0, {"left": np.array([np.nan, 1, 2, 3, 4, np.inf])})
    [(_, _, rec)] = list(read_log(path))
    assert rec == {"left": [None, 1.0, 2.0, 3.0, 4.0, None]}
    jsonschema.validate(rec, default_registry()[WRENCH_ESTIMATE].schema)


def test_same_inputs_give_the_same_bytes(tmp_path):
    """Lockstep determinism: two writers fed the same records produce identical files."""
    recs = _records(60)
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    _write(a, recs, chunk_size_bytes=8192, metadata={"seed": "0"})
    _write(b, recs, chunk_size_bytes=8192, metadata={"seed": "0"})
    assert a.read_bytes() == b.read_bytes()


def test_fast_message_path_writes_the_same_bytes_as_mcaps_add_message(tmp_path):
    """The writer's direct message appender gives byte for byte the file mcap's Writer.add_message
    gives (records, chunk message indexes, statistics), over several chunks, a rotation and
    out-of-order log times."""
    recs = _records(80)
    recs[5], recs[9] = (recs[5][0], recs[9][1], recs[5][2]), (recs[9][0], recs[5][1], recs[9][2])  # out of order
    kw = dict(chunk_size_bytes=4096, metadata={"seed": "0"}, rotate_bytes=20_000)
    fast = _write(tmp_path / "fast.mcap", recs, **kw)
    slow = _write(tmp_path / "slow.mcap", recs, _fast_path=False, **kw)
    assert len(fast.files) == len(slow.files) >= 2
    for a, b in zip(fast.files, slow.files):
        assert a.read_bytes() == b.read_bytes()


def test_chunk_duration_bounds_the_log_time_span_of_each_chunk(tmp_path):
    """With chunk_duration_ns, no chunk spans more than that much log time (plus one record period)."""
    recs = [(LOWSTATE, k * 2_000_000, {"q": [0.0] * 29, "dq": [0.0] * 29, "tau_est": [0.0] * 29}) for k in range(300)]
    path = tmp_path / "dur.mcap"
    _write(path, recs, chunk_duration_ns=100_000_000)
    with open(path, "rb") as f:
        cis = make_reader(f).get_summary().chunk_indexes
    assert len(cis) >= 5
    assert all(ci.message_end_time - ci.message_start_time <= 100_000_000 for ci in cis)


# ---------------------------------------------------------------------------- rotation and naming


def test_directory_mode_names_files_and_rotation_by_size_splits_into_readable_parts(tmp_path):
    """A directory gets kpid-YYYYmmdd-HHMMSS-<pid>-000.mcap (UTC); rotation by size adds -001, -002, ...;
    each part is a complete MCAP file with all channels, and the parts together hold every message in order."""
    recs = _records(300)
    t_wall = 1_700_000_000.0  # 2023-11-14 22:13:20 UTC
    w = _write(tmp_path, recs, chunk_size_bytes=8 * 1024, rotate_bytes=24 * 1024, wall_time_s=t_wall, pid=4242)
    files = w.files
    assert len(files) >= 3
    assert [p.name for p in files] == [f"kpid-20231114-221320-4242-{i:03d}.mcap" for i in range(len(files))]
    assert sorted(tmp_path.iterdir()) == files
    total = 0
    for p in files:
        with open(p, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            assert summary is not None
            assert {c.topic for c in summary.channels.values()} == set(EXPECTED_TOPICS)
            n = sum(1 for _ in reader.iter_messages())
        assert n == summary.statistics.message_count > 0
        total += n
        s = summarize(p)
        assert s["complete"] and not s["recovered"]
    assert total == len(recs)
    got = list(read_log(files))
    assert got == [(topic, t, _normalise(p, topic)) for topic, t, p in recs]
    assert summarize(files[-1])["dropped"] == {}


def test_directory_mode_never_overwrites_an_existing_run(tmp_path):
    """Two writers created in the same second by the same pid get different file names."""
    a = McapLogWriter(tmp_path, wall_time_s=1_700_000_000.0, pid=7)
    b = McapLogWriter(tmp_path, wall_time_s=1_700_000_000.0, pid=7)
    a.close()
    b.close()
    assert a.files[0] != b.files[0]
    assert a.files[0].name == "kpid-20231114-221320-7-000.mcap"
    assert len(list(tmp_path.iterdir())) == 2


# ---------------------------------------------------------------------------- crash recovery


def test_truncated_file_yields_exactly_its_complete_chunks(tmp_path):
    """Cutting a many-chunk file at any offset (kill -9 before close) returns, without raising, exactly the
    messages of the chunks that end before the cut: a prefix of what was written."""
    recs = _records(200)
    full = tmp_path / "full.mcap"
    _write(full, recs, chunk_size_bytes=6 * 1024)
    expected = [(topic, t, _normalise(p, topic)) for topic, t, p in recs]
    table = _chunk_table(full)
    assert len(table) >= 10
    data = full.read_bytes()
    ends = [e for e, _ in table]
    cuts = {0, 3, 8, 20, ends[0] - 1, ends[0], ends[0] + 7, ends[3] - 100, ends[3], ends[-1], len(data) - 1, len(data) - 30}
    cuts |= {(ends[i] + ends[i + 1]) // 2 for i in range(0, len(ends) - 1, 3)}
    cut_file = tmp_path / "cut.mcap"
    for cut in sorted(cuts):
        cut_file.write_bytes(data[:cut])
        res = read_log_with_info(cut_file)
        n = _expected_prefix(table, cut)
        assert res.messages == expected[:n], f"cut at {cut}"
        assert res.recovered and not res.complete, f"cut at {cut}"
        assert res.stop_reason, f"cut at {cut}"
        assert res.chunks == sum(1 for e in ends if e <= cut)
        if cut >= ends[0]:
            assert res.messages
        assert list(read_log(cut_file)) == res.messages  # the plain iterator does not raise either
    whole = read_log_with_info(full)
    assert whole.complete and not whole.recovered and whole.messages == expected
    assert whole.chunks == len(ends) and whole.message_count == len(recs)


def test_corrupt_chunk_stops_reading_before_it(tmp_path):
    """A byte flipped inside a chunk's data stops the scan at that chunk: earlier chunks are returned."""
    recs = _records(120)
    full = tmp_path / "full.mcap"
    _write(full, recs, chunk_size_bytes=6 * 1024)
    table = _chunk_table(full)
    data = bytearray(full.read_bytes())
    mid = (table[2][0] + table[3][0]) // 2  # inside chunk 3 (index 3)
    data[mid] ^= 0xFF
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    res = read_log_with_info(bad)
    n = _expected_prefix(table, table[2][0])
    assert [(t, ts) for t, ts, _ in res.messages] == [(t, ts) for t, ts, _ in recs[:n]]
    assert res.recovered and "chunk" in res.stop_reason.lower()
    assert res.stop_offset == table[2][0] or res.stop_offset > table[2][0]


_CHILD = textwrap.dedent(
    """
    import os, sys
    sys.path.insert(0, {tests!r})
    from test_log import _records
    from kpid.log import McapLogWriter
    w = McapLogWriter({path!r}, chunk_size_bytes=6 * 1024)
    recs = _records(160)[: {n_total}]
    for topic, t, p in recs[: {n_flush}]:
        w.write(topic, t, p)
    w.flush()
    for topic, t, p in recs[{n_flush}:]:
        w.write(topic, t, p)
    {ending}
    """
)


def _reference(path: Path, n_flush: int, n_total: int) -> list:
    recs = _records(160)[:n_total]
    with McapLogWriter(path, chunk_size_bytes=6 * 1024) as w:
        for topic, t, p in recs[:n_flush]:
            w.write(topic, t, p)
        w.flush()
        for topic, t, p in recs[n_flush:]:
            w.write(topic, t, p)
    return [(topic, t, _normalise(p, topic)) for topic, t, p in recs]


def _run_child(path: Path, n_flush: int, n_total: int, ending: str, wait_for_kill: bool) -> None:
    code = _CHILD.format(tests=str(Path(__file__).parent), path=str(path), n_flush=n_flush, n_total=n_total, ending=ending)
    if wait_for_kill:
        proc = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, cwd=REPO)
        try:
            line = proc.stdout.readline()  # the child prints READY after its last write
            assert line.strip() == b"READY"
        finally:
            proc.send_signal(signal.SIGKILL)
            proc.wait(timeout=30)
        assert proc.returncode == -signal.SIGKILL
    else:
        subprocess.run([sys.executable, "-c", code], check=True, cwd=REPO, timeout=60)


def _check_crashed(tmp_path: Path, crashed: Path, n_flush: int, n_total: int) -> int:
    ref = tmp_path / "ref.mcap"
    expected = _reference(ref, n_flush, n_total)
    raw = crashed.read_bytes()
    assert ref.read_bytes().startswith(raw)  # what the dead writer left is a prefix of the clean file
    res = read_log_with_info(crashed)
    n = _expected_prefix(_chunk_table(ref), len(raw))
    assert n < len(expected)  # the chunk being filled was lost
    assert res.messages == expected[:n]
    assert res.recovered and not res.complete and not res.data_complete
    s = summarize(crashed)
    assert s["message_count"] == n and not s["complete"] and s["dropped"] is None
    return n


def test_writer_killed_with_sigkill_keeps_every_flushed_and_finished_chunk(tmp_path):
    """A writer killed with SIGKILL right after flush() plus two more records loses only those two:
    every message before the flush is recovered (finished chunks are never left in a user-space buffer)."""
    crashed = tmp_path / "crashed.mcap"
    n_flush, n_total = 97, 99
    _run_child(crashed, n_flush, n_total, "print('READY', flush=True); sys.stdin.read()", wait_for_kill=True)
    n = _check_crashed(tmp_path, crashed, n_flush, n_total)
    assert n == n_flush


def test_writer_that_exits_without_close_leaves_its_complete_chunks(tmp_path):
    """A process that ends with os._exit (no close, no summary, no footer) leaves a file from which kpid's
    reader returns, without raising, exactly the messages of its complete chunks."""
    crashed = tmp_path / "crashed.mcap"
    n_flush, n_total = 97, 10_000
    _run_child(crashed, n_flush, n_total, "os._exit(0)", wait_for_kill=False)
    n = _check_crashed(tmp_path, crashed, n_flush, n_total)
    assert n > n_flush


def test_empty_and_foreign_files(tmp_path):
    """A zero-length file (killed right after creation) is recovered empty; a non-MCAP or missing file raises."""
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    res = read_log_with_info(empty)
    assert res.messages == [] and res.recovered
    other = tmp_path / "other.mcap"
    other.write_bytes(b"PK\x03\x04 not an mcap file")
    with pytest.raises(LogReadError) as e:
        list(read_log(other))
    assert str(other) in str(e.value)
    with pytest.raises(LogReadError):
        list(read_log(tmp_path / "missing.mcap"))


# ---------------------------------------------------------------------------- bad input and failures


def test_bad_payloads_are_counted_and_skipped_never_raised(tmp_path):
    """Unencodable payloads, non-object payloads, bad times, unknown topics and bad bytes return False,
    are counted per topic with a reason, and do not disturb the good records around them."""
    path = tmp_path / "bad.mcap"
    good = {"q": [0.0] * 29, "dq": [0.0] * 29, "tau_est": [0.0] * 29}
    w = McapLogWriter(path)
    assert w.write(LOWSTATE, 1, good)
    assert not w.write(LOWSTATE, 2, {"q": object()})
    assert not w.write(LOWSTATE, 3, [1.0, 2.0])
    assert not w.write(LOWSTATE, 4.5, good)
    assert not w.write(LOWSTATE, -1, good)
    assert not w.write(LOWCMD, 5, {"tau": np.array([1 + 2j])})
    assert not w.write(LOWCMD, 6, b"not cdr")  # a binary channel takes bytes only as a CDR message
    assert not w.write(EVENTS, 6, b"not json")
    assert not w.write(LOWCMD, 6, b'{"pre": "encoded"}')
    assert not w.write(LOWCMD, 6, {"tau": [0.0] * 29, "not_a_field": 1})
    assert not w.write("/nope", 7, good)
    assert w.write(LOWSTATE, np.int64(8), good)
    cdr = default_registry()[LOWCMD].codec.encode({"tau": [1.5] * 29})
    assert w.write(LOWCMD, 9, cdr)
    assert w.write(EVENTS, 9, b'{"pre": "encoded"}')
    w.close()
    assert w.dropped[LOWSTATE] == 4 and w.dropped[LOWCMD] == 4 and w.dropped["/nope"] == 1 and w.dropped[EVENTS] == 1
    assert "encode" in w.drop_reasons[LOWCMD] or "CDR" in w.drop_reasons[LOWCMD]
    assert "JSON object" in w.drop_reasons[EVENTS]
    assert "unknown topic" in w.drop_reasons["/nope"]
    assert w.written[LOWSTATE] == 2 and w.written[LOWCMD] == 1
    got = list(read_log(path))
    assert [(t, ts) for t, ts, _ in got] == [(LOWSTATE, 1), (LOWSTATE, 8), (LOWCMD, 9), (EVENTS, 9)]
    assert got[2][2] == {"tau": [1.5] * 29} and got[3][2] == {"pre": "encoded"}
    assert summarize(path)["dropped"] == {LOWSTATE: 4, LOWCMD: 4, "/nope": 1, EVENTS: 1}
    assert not w.write(LOWSTATE, 10, good)  # after close: dropped, not raised
    assert w.drop_reasons[LOWSTATE] == "writer closed"


def test_open_failure_raises_kpid_error_naming_the_path(tmp_path):
    """A missing directory, a file in a missing directory or an unwritable directory raises LogOpenError
    (a KpidError) that names the path."""
    for target in (tmp_path / "no_such_dir", tmp_path / "missing" / "run.mcap"):
        with pytest.raises(LogOpenError) as e:
            McapLogWriter(target)
        assert isinstance(e.value, KpidError)
        assert str(target) in str(e.value) and e.value.path == str(target)
    if os.geteuid() != 0:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        try:
            with pytest.raises(LogOpenError) as e:
                McapLogWriter(ro)
            assert str(ro) in str(e.value)
        finally:
            ro.chmod(0o700)
    full = tmp_path / "full.mcap"
    if Path("/dev/full").exists():
        full.symlink_to("/dev/full")
        with pytest.raises(LogOpenError) as e:
            McapLogWriter(full)
        assert str(full) in str(e.value)


def test_bad_options_raise_with_the_value_and_choices(tmp_path):
    """Unknown compression or non-positive sizes raise LogOptionError before any file is created."""
    with pytest.raises(LogOptionError) as e:
        McapLogWriter(tmp_path / "x.mcap", compression="gzip")
    assert e.value.value == "gzip" and "zstd" in e.value.choices
    with pytest.raises(LogOptionError):
        McapLogWriter(tmp_path / "x.mcap", chunk_size_bytes=0)
    with pytest.raises(LogOptionError):
        McapLogWriter(tmp_path / "x.mcap", rotate_bytes=-5)
    with pytest.raises(LogOptionError):
        McapLogWriter(tmp_path / "x.mcap", metadata={"a": 1})
    assert not (tmp_path / "x.mcap").exists()


def test_file_system_failure_mid_run_drops_records_and_close_raises(tmp_path):
    """If the disk fails while writing, write() keeps returning False (counted) and close() raises
    LogWriteError naming the file; the chunks written before the failure stay readable."""
    path = tmp_path / "fail.mcap"
    w = McapLogWriter(path, chunk_size_bytes=2048)
    rec = {"q": [0.5] * 29, "dq": [0.0] * 29, "tau_est": [0.0] * 29}
    for k in range(20):
        assert w.write(LOWSTATE, k, rec)

    def enospc(data):
        raise OSError(28, "No space left on device")

    w._sink.write = enospc  # fault injection: the file system refuses further writes
    results = [w.write(LOWSTATE, 100 + k, rec) for k in range(40)]
    assert not all(results)
    assert w.error is not None
    with pytest.raises(LogWriteError) as e:
        w.close()
    assert str(path) in str(e.value)
    w.close()  # raises once only
    got = list(read_log(path))
    assert 0 < len(got) <= 20 + results.count(True)


def test_wire_channels_carry_wire_messages_and_validate_against_their_struct_schemas(tmp_path):
    """/contract, /events and /interaction_state use the JSON Schemas generated from the kpid.wire Structs;
    the shipped wire examples and an Event Struct written there validate, and a field the wire does not
    know fails validation."""
    from kpid.wire.events import Event

    examples = REPO / "schemas" / "examples"
    path = tmp_path / "wire.mcap"
    with McapLogWriter(path) as w:
        assert w.write("/events", 1, Event(kind="applied", t_ns=1, contract_id="c-1"))
        assert w.write("/events", 2, json.loads((examples / "event.json").read_text()))
        assert w.write("/interaction_state", 3, json.loads((examples / "interaction_state.json").read_text()))
        assert w.write("/contract", 4, json.loads((examples / "winch_contract.json").read_text()))
    with open(path, "rb") as f:
        reader = make_reader(f)
        seen = set()
        for schema, channel, message in reader.iter_messages():
            assert schema.name.startswith("kpid.wire.")
            s = json.loads(schema.data)
            assert s["type"] == "object"
            record = json.loads(message.data)
            jsonschema.validate(record, s)
            with pytest.raises(jsonschema.ValidationError):
                jsonschema.validate({**record, "not_a_wire_field": 1}, s)
            seen.add(channel.topic)
    assert seen == {"/events", "/interaction_state", "/contract"}
