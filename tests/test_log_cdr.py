"""The log's 500 Hz channels in CDR (kpid.log.cdr, kpid.log.binary_channels): the records read back
as they were written (float32), the daemon's direct path agrees with the dict path, and a reader
that is not kpid's (mcap-ros2-support) decodes the same numbers from the published ros2msg schema."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from kpid.daemon import logrec
from kpid.daemon.seqlock import Record
from kpid.log import McapLogWriter, default_registry, read_log
from kpid.log.binary_channels import CODECS, LOWSTATE, REFERENCE
from kpid.log.cdr import CdrError, CdrType, Field
from kpid.log.reader import LogReader

BINARY = ("/lowstate", "/lowcmd", "/reference/left", "/reference/right")


def _f32(x):
    """A record at the CDR channels' precision: floats to float32 (temperatures keep their 0.01 °C)."""
    if isinstance(x, dict):
        return {k: v if k.endswith("temperature_c") else _f32(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_f32(v) for v in x]
    if isinstance(x, float):
        return float(np.float32(x)) if math.isfinite(x) else None
    return x


def _filled(layout, seed: int) -> Record:
    """A ring record of ``layout`` with every field drawn (ints small and positive)."""
    rng = np.random.default_rng(seed)
    r = Record(layout)
    for name in layout.fields:
        a = r[name]
        if name in ("mode", "motor_mode", "motor_fault", "clamped"):  # flags and modes: small integers
            a[:] = rng.integers(0, 2, a.size)
        elif name in ("temperature_c", "casing_temperature_c"):
            a[:] = np.where(rng.random(a.size) < 0.2, np.nan, rng.uniform(25, 90, a.size))
        else:
            a[:] = rng.integers(0, 5, a.size) if layout.kind[name] == "i" else rng.normal(0, 3, a.size)
    return r


def test_cdr_layout_is_plain_little_endian_cdr_aligned_from_the_header():
    """Each field at its own alignment, counted after the 4-byte encapsulation header; strings as
    uint32 length (with the NUL), bytes, NUL, each length 4-aligned — checked by hand with struct."""
    t = CdrType("x/msg/T", [Field("a", "uint8"), Field("b", "float64"), Field("c", "float32", 3), Field("d", "bool")],
                strings=("s", "u"))
    assert t.offsets["b"] == 8 and t.offsets["c"] == 16 and t.fixed_size == 29
    data = t.pack_values([7, -2.5, 1.0, 2.0, 3.0, True], {"s": "hé", "u": ""})
    assert data[:4] == b"\x00\x01\x00\x00"
    body = data[4:]
    assert body[0] == 7 and struct.unpack_from("<d", body, 8)[0] == -2.5
    assert struct.unpack_from("<3f", body, 16) == (1.0, 2.0, 3.0) and body[28] == 1
    assert struct.unpack_from("<I", body, 32)[0] == 4 and body[36:40] == "hé".encode() + b"\x00"
    assert struct.unpack_from("<I", body, 40)[0] == 1 and body[44:45] == b"\x00" and len(body) == 45
    values, strings = t.unpack_values(data)
    assert values[t.slices["b"][0]] == -2.5 and strings == {"s": "hé", "u": ""}
    with pytest.raises(CdrError):
        t.unpack_values(data[:20])
    with pytest.raises(CdrError):
        t.unpack_values(data[:-1])  # the last string's NUL is missing
    assert "float32[3] c" in t.schema_text() and "string u" in t.schema_text()


@pytest.mark.parametrize("topic", BINARY)
def test_the_daemons_direct_path_writes_the_records_of_the_dict_path(topic):
    """The logger turns ring records straight into CDR (no dict); read back, they equal the dicts the
    JSON path makes from the same ring record, at float32 precision, with the same keys."""
    lay = logrec.BIN_LAYOUT[topic]
    for seed in range(5):
        r = _filled(lay, seed)
        if topic.startswith("/reference/"):
            r["hand"][0], r["motion"][0] = seed % 2, seed % len(logrec.MOTIONS)
        if topic == "/lowcmd":
            r["daemon_mode"][0] = seed % 4
        tail = b"winch-1" if seed % 2 else b""
        payload = r.raw.tobytes() + tail
        tid = logrec.TOPIC_ID[topic]
        _, as_dict = logrec.decode(tid, logrec.BIN, payload)
        _, cdr = logrec.decode(tid, logrec.BIN, payload, frozenset(BINARY))
        assert isinstance(cdr, bytes)
        got = CODECS[topic].decode(cdr)
        assert got == _f32(as_dict)


def test_records_keep_their_keys_none_and_nested_imu():
    """A lockstep record (fewer keys than the daemon's) reads back with exactly its keys; NaN and
    None read back as None; temperatures keep 0.01 °C; unknown keys and complex values are refused."""
    c = CODECS["/lowstate"]
    d = {"tick": 3, "q": [0.25] * 29, "dq": [float("nan")] + [1.0] * 28, "tau_est": [None] * 29,
         "imu": {"quat_wxyz": [1.0, 0.0, 0.0, 0.0], "gyro_rad_s": [0.0, 0.5, 0.0], "acc_m_s2": [0.0, 0.0, 9.81]},
         "temperature_c": [36.57] * 28 + [None], "motor_status_bits": [0x200] + [0] * 28}
    got = c.decode(c.encode(d))
    assert set(got) == set(d) and set(got["imu"]) == set(d["imu"])
    assert got["dq"][0] is None and got["tau_est"] == [None] * 29 and got["q"] == [0.25] * 29
    assert got["temperature_c"][0] == 36.57 and got["temperature_c"][-1] is None
    assert got["motor_status_bits"][0] == 0x200 and got["tick"] == 3
    with pytest.raises(KeyError, match="velocity"):
        c.encode({**d, "velocity": 1})
    with pytest.raises(TypeError):
        c.encode({"q": np.array([1 + 2j] * 29)})
    r = CODECS["/reference/left"]
    ref = {"hand": "left", "pos_m": [0.1, 0.2, 0.3], "contract_id": None, "motion": ""}
    assert r.decode(r.encode(ref)) == _f32(ref)


def test_a_log_written_in_cdr_reads_the_same_in_kpid_and_in_mcap_ros2(tmp_path):
    """Written through the writer: kpid's reader yields the records (float32); mcap-ros2-support,
    knowing nothing of kpid, decodes the same numbers from the file's ros2msg schemas."""
    mcap_ros2 = pytest.importorskip("mcap_ros2.decoder")
    from mcap.reader import make_reader

    rng = np.random.default_rng(7)
    recs = []
    for k in range(200):
        recs.append(("/lowstate", k * 2_000_000, {"tick": k, "q": rng.normal(size=29).tolist(),
                                                  "dq": rng.normal(size=29).tolist(), "tau_est": [0.5] * 29}))
        recs.append(("/reference/right", k * 2_000_000 + 1, {"hand": "right", "pos_m": rng.normal(size=3).tolist(),
                                                             "motion": "line", "contract_id": "c-1"}))
        recs.append(("/events", k * 2_000_000 + 2, {"kind": "x", "n": k}))
    path = tmp_path / "run.mcap"
    with McapLogWriter(path, chunk_size_bytes=16 * 1024) as w:
        for topic, t, p in recs:
            assert w.write(topic, t, p)
    got = list(read_log(path))
    assert got == [(tp, t, _f32(p) if tp in BINARY else p) for tp, t, p in recs]
    with open(path, "rb") as f:
        ours = [p for tp, _, p in got if tp != "/events"]
        theirs = list(make_reader(f, decoder_factories=[mcap_ros2.DecoderFactory()]).iter_decoded_messages(
            topics=["/lowstate", "/reference/right"], log_time_order=False))
    assert len(theirs) == len(ours)
    for (schema, channel, _m, msg), mine in zip(theirs, ours):
        assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
        if channel.topic == "/lowstate":
            assert schema.name == LOWSTATE.name and msg.tick == mine["tick"] and list(msg.q) == mine["q"]
        else:
            assert schema.name == REFERENCE.name and msg.hand == "right" and msg.contract_id == "c-1"
            assert list(msg.pos_m) == mine["pos_m"]


def test_old_json_logs_still_read_and_unknown_encodings_are_counted(tmp_path):
    """A log written with ``high_rate = "json"`` (as every log before the CDR channels) reads with the
    same keys; a channel in an encoding kpid does not know is counted as undecodable, not raised."""
    rec = {"q": [0.1] * 29, "dq": [0.0] * 29, "tau": [0.0] * 29, "kp": [0.0] * 29, "kd": [0.0] * 29,
           "mode": [1] * 29, "mode_machine": 5}
    old, new = tmp_path / "old.mcap", tmp_path / "new.mcap"
    for path, reg in ((old, default_registry("json")), (new, default_registry())):
        with McapLogWriter(path, channels=reg) as w:
            w.write("/lowcmd", 1, rec)
    (_, _, a), = read_log(old)
    (_, _, b), = read_log(new)
    assert a == rec and b == _f32(rec) and set(a) == set(b)
    from mcap.writer import Writer

    odd = tmp_path / "odd.mcap"
    with open(odd, "wb") as f:
        w = Writer(f)
        w.start("kpid", "test")
        sid = w.register_schema("x", "protobuf", b"")
        cid = w.register_channel("/lowcmd", "protobuf", sid)
        w.add_message(cid, 1, b"\x08\x01", 1)
        w.finish()
    r = LogReader(odd)
    assert list(r.messages()) == [] and r.info.undecodable == 1


def test_cdr_is_smaller_than_json_for_the_500hz_channels(tmp_path):
    """Not a benchmark (tools/bench_log_size.py measures a real run): the same smooth-plus-noise
    LowState stream makes a smaller file in CDR than in JSON."""
    rng = np.random.default_rng(0)
    sizes = {}
    for enc in ("cdr", "json"):
        path = tmp_path / f"{enc}.mcap"
        with McapLogWriter(path, channels=default_registry(enc)) as w:
            for k in range(1000):
                w.write("/lowstate", k, {"tick": k, "q": (np.sin(k * 0.01 + np.arange(29)) + rng.normal(0, 1e-4, 29)),
                                         "dq": rng.normal(0, 0.01, 29), "tau_est": rng.normal(0, 1, 29)})
        sizes[enc] = path.stat().st_size
    assert sizes["cdr"] < 0.6 * sizes["json"], sizes
