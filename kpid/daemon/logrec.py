"""Log records as they travel through the rings, and their decoding into the MCAP channels.

A ring record carries the topic as its index in :data:`kpid.log.channels.TOPICS` and a flag:
``JSON`` (the payload is one JSON object, written to the log as is) or ``BIN`` (the payload is a
:class:`~kpid.daemon.seqlock.Layout` record, optionally followed by a UTF-8 tail; the logger
turns it into the same dict the lockstep runtime logs, see :mod:`kpid.runtime.records`).
Producers at 500 Hz (backend, impedance) only copy numbers; the logger does the JSON work.
"""

from __future__ import annotations

import numpy as np

from kpid.daemon import layout as L
from kpid.daemon.seqlock import Layout, Record
from kpid.log import binary_channels as BC
from kpid.log.channels import TOPICS
from kpid.runtime.records import temperatures_c
from kpid.wire.motions import MOTION_TYPES

JSON, BIN = 0, 1
TOPIC_ID = {t: i for i, t in enumerate(TOPICS)}

LOWCMD_LOG = Layout(
    [(n, L.LOWCMD.sl[n].stop - L.LOWCMD.sl[n].start, L.LOWCMD.kind[n]) for n in L.LOWCMD.fields]
    + [("tau_requested", L.N, "f"), ("clamped", L.N, "f")]
)
REF_LOG = Layout([
    ("hand", 1, "i"), ("motion", 1, "i"), ("applied_seq", 1, "i"),
    ("pos", 3, "f"), ("quat", 4, "f"), ("twist", 6, "f"), ("phase", 1, "f"), ("rho", 1, "f"),
    ("nominal_pos", 3, "f"), ("nominal_quat", 4, "f"), ("palm_pos", 3, "f"), ("lead", 1, "f"), ("gate", 1, "f"),
])
WRENCH_GT = Layout([("left", 6, "f"), ("right", 6, "f")])
TIMING_LOG = Layout([
    ("loop", 1, "i"), ("tick", 1, "i"), ("deadline_ns", 1, "i"), ("start_ns", 1, "i"), ("duration_ns", 1, "i"),
    ("slack_ns", 1, "i"), ("period_ns", 1, "i"), ("missed", 1, "i"),
])
#: Motion code of a /reference record -> the motion core's ``name``: 0 is "" (none/unknown), then
#: the wire motion types in kpid.wire.MOTION_TYPES order (hold 1, line 2, circle 3, waypoints 4,
#: stream 5, new types appended), so logs already written keep decoding.
MOTIONS: tuple[str, ...] = ("", *MOTION_TYPES)
MOTION_CODE = {m: i for i, m in enumerate(MOTIONS)}
HAND_CODE = {"left": 0, "right": 1}
HANDS = ("left", "right")

#: binary layout of each binary topic
BIN_LAYOUT: dict[str, Layout] = {
    "/lowstate": L.LOWSTATE,
    "/lowcmd": LOWCMD_LOG,
    "/reference/left": REF_LOG,
    "/reference/right": REF_LOG,
    "/theta": L.THETA,
    "/wrench_estimate": L.WRENCH,
    "/wrench_ground_truth": WRENCH_GT,
    "/loop_timing": TIMING_LOG,
}


def _rec(layout: Layout, payload: bytes) -> tuple[Record, bytes]:
    raw = np.frombuffer(payload[: layout.nbytes], dtype=np.uint8).copy()
    return Record(layout, raw), payload[layout.nbytes :]


def _l(rec: Record, name: str) -> list:
    return rec[name].tolist()


def _lowstate(r: Record, tail: bytes) -> dict:
    return {
        "tick": r.get_int("tick"), "q": _l(r, "q"), "dq": _l(r, "dq"), "ddq": _l(r, "ddq"), "tau_est": _l(r, "tau_est"),
        "imu": {"quat_wxyz": _l(r, "imu_quat_wxyz"), "gyro_rad_s": _l(r, "imu_gyro_rad_s"),
                "acc_m_s2": _l(r, "imu_accel_m_s2")},
        "mode_machine": r.get_int("mode_machine"), "t_ns": r.get_int("t_ns"),
        "motor_mode": r["motor_mode"].astype(int).tolist(), "motor_fault": (r["motor_fault"] != 0).tolist(),
        "motor_status_bits": _l(r, "motor_status_bits"), "temperature_c": temperatures_c(r["temperature_c"]),
        "casing_temperature_c": temperatures_c(r["casing_temperature_c"]),
    }


def _lowcmd(r: Record, tail: bytes) -> dict:
    return {
        "q": _l(r, "q"), "dq": _l(r, "dq"), "tau": _l(r, "tau"), "kp": _l(r, "kp"), "kd": _l(r, "kd"),
        "mode": r["mode"].astype(int).tolist(), "mode_machine": r.get_int("mode_machine"),
        "tau_requested": _l(r, "tau_requested"), "clamped": (r["clamped"] != 0).tolist(),
        "damping": bool(r.get_int("damping")), "daemon_mode": _mode_name(r.get_int("daemon_mode")),
        "seq": r.get_int("seq"),
    }


def _mode_name(code: int) -> str:
    from kpid.wire import MODES

    return MODES[code] if 0 <= code < len(MODES) else "?"


def _reference(r: Record, tail: bytes) -> dict:
    m = r.get_int("motion")
    return {
        "hand": HANDS[r.get_int("hand")], "pos_m": _l(r, "pos"), "quat_wxyz": _l(r, "quat"), "twist": _l(r, "twist"),
        "phase": r.get_float("phase"), "rho": r.get_float("rho"), "nominal_pos_m": _l(r, "nominal_pos"),
        "nominal_quat_wxyz": _l(r, "nominal_quat"), "motion": MOTIONS[m] if 0 <= m < len(MOTIONS) else "",
        "contract_id": tail.decode("utf-8", "replace") or None, "palm_pos_m": _l(r, "palm_pos"),
        "lead_m": r.get_float("lead"), "gate": r.get_float("gate"),
    }


def _theta(r: Record, tail: bytes) -> dict:
    return {
        h: {"stiffness": r[f"{h}.K"].reshape(6, 6).tolist(), "damping": r[f"{h}.D"].reshape(6, 6).tolist(),
            "rho": float(r[f"{h}.rho"][0]), "feedforward": _l(r, f"{h}.ff")}
        for h in HANDS
    } | {"contract_seq": r.get_int("seq")}


def _wrench(r: Record, tail: bytes) -> dict:
    return {"left": _l(r, "left"), "right": _l(r, "right"), "calibrated": bool(r.get_int("calibrated"))}


def _wrench_gt(r: Record, tail: bytes) -> dict:
    return {"left": _l(r, "left"), "right": _l(r, "right")}


def _timing(r: Record, tail: bytes) -> dict:
    code = r.get_int("loop")
    return {
        "loop": L.TIMED[code] if 0 <= code < len(L.TIMED) else "?", "tick": r.get_int("tick"),
        "deadline_ns": r.get_int("deadline_ns"), "start_ns": r.get_int("start_ns"),
        "duration_ns": r.get_int("duration_ns"), "slack_ns": r.get_int("slack_ns"),
        "period_ns": r.get_int("period_ns"), "missed": r.get_int("missed"), "kind": "miss",
    }


_DECODE = {
    "/lowstate": _lowstate, "/lowcmd": _lowcmd, "/reference/left": _reference, "/reference/right": _reference,
    "/theta": _theta, "/wrench_estimate": _wrench, "/wrench_ground_truth": _wrench_gt, "/loop_timing": _timing,
}


# -- straight to CDR (the log's binary channels, kpid.log.binary_channels): no Record, no dict ----
class _Direct:
    """One ring layout -> one CDR type: per CDR field (in wire order) where its values come from in
    the ring record (a float64 or int64 field of ``layout``) and how they convert; the message is
    one ``struct`` pack of the concatenated values (``CdrType.pack_values``)."""

    def __init__(self, layout: Layout, codec, plan: dict[str, tuple[str, str]], strings=None):
        self.layout, self.codec, self.strings = layout, codec, strings
        self.steps = []
        for fld in codec.cdr.fields:
            if fld.name == "present":
                self.steps.append(("const", codec.mask_all, None))
                continue
            src, how = plan[fld.name]
            self.steps.append((how, layout.sl[src], layout.kind[src]))

    def __call__(self, payload: bytes, tail: bytes) -> bytes:
        n = self.layout.nwords
        f = np.frombuffer(payload, dtype=np.float64, count=n)
        i = f.view(np.int64)
        vals: list = []
        for how, sl, kind in self.steps:
            if how == "const":
                vals.append(sl)
                continue
            a = (f if kind == "f" else i)[sl]
            if how == "num":  # floats, or ints from an int field
                vals.extend(a.tolist())
            elif how == "int":  # an int stored in a float field (modes)
                vals.extend(a.astype(np.int64).tolist())
            elif how == "bool":
                vals.extend((a != 0).tolist())
            elif how == "scalar_bool":
                vals.append(bool(a[0] != 0))
            else:  # "centi": temperatures [°C] -> int16 centi-degrees, NaN unknown
                vals.extend(np.where(np.isnan(a), BC.UNKNOWN_CC, np.clip(np.rint(a * 100), -32767, 32767))
                            .astype(np.int64).tolist())
        return self.codec.cdr.pack_values(vals, self.strings(i, tail) if self.strings else None)


def _same(*names: str) -> dict[str, tuple[str, str]]:
    return {n: (n, "num") for n in names}


def _ref_strings(i, tail: bytes) -> dict[str, str]:
    sl = REF_LOG.sl
    m = int(i[sl["motion"]][0])
    return {"hand": HANDS[int(i[sl["hand"]][0])], "motion": MOTIONS[m] if 0 <= m < len(MOTIONS) else "",
            "contract_id": tail.decode("utf-8", "replace")}


def _cmd_strings(i, tail: bytes) -> dict[str, str]:
    return {"daemon_mode": _mode_name(int(i[LOWCMD_LOG.sl["daemon_mode"]][0]))}


_CDR = {
    "/lowstate": _Direct(L.LOWSTATE, BC.CODECS["/lowstate"], {
        **_same("t_ns", "q", "dq", "ddq", "tau_est", "imu_quat_wxyz", "imu_gyro_rad_s", "imu_accel_m_s2", "tick",
                "mode_machine", "motor_status_bits"),
        "temperature_cc": ("temperature_c", "centi"), "casing_temperature_cc": ("casing_temperature_c", "centi"),
        "motor_mode": ("motor_mode", "int"), "motor_fault": ("motor_fault", "bool")}),
    "/lowcmd": _Direct(LOWCMD_LOG, BC.CODECS["/lowcmd"], {
        **_same("seq", "q", "dq", "tau", "kp", "kd", "tau_requested", "mode_machine"),
        "mode": ("mode", "int"), "clamped": ("clamped", "bool"), "damping": ("damping", "scalar_bool")},
        _cmd_strings),
}
_CDR["/reference/left"] = _CDR["/reference/right"] = _Direct(REF_LOG, BC.CODECS["/reference/left"], {
    "pos_m": ("pos", "num"), "quat_wxyz": ("quat", "num"), "twist": ("twist", "num"), "phase": ("phase", "num"),
    "rho": ("rho", "num"), "nominal_pos_m": ("nominal_pos", "num"), "nominal_quat_wxyz": ("nominal_quat", "num"),
    "palm_pos_m": ("palm_pos", "num"), "lead_m": ("lead", "num"), "gate": ("gate", "num")}, _ref_strings)


def decode(topic_id: int, flags: int, payload: bytes, binary: frozenset[str] | set[str] = frozenset()) -> tuple[str, dict | bytes]:
    """(topic, payload for :meth:`McapLogWriter.write`) of one ring record: for a topic in ``binary``
    (the log's CDR channels) the CDR message itself, else the record's dict (or its JSON as is).
    Raises KeyError/ValueError for an unknown topic or a short binary record."""
    topic = TOPICS[topic_id]
    if flags == JSON:
        return topic, payload
    lay = BIN_LAYOUT[topic]
    if len(payload) < lay.nbytes:
        raise ValueError(f"{topic}: binary record of {len(payload)} bytes, expected {lay.nbytes}")
    if topic in binary:
        return topic, _CDR[topic](payload, payload[lay.nbytes:])
    rec, tail = _rec(lay, payload)
    return topic, _DECODE[topic](rec, tail)


def push_json(ring, topic: str, t_ns: int, data: bytes) -> bool:
    return ring.push(TOPIC_ID[topic], t_ns, data, JSON)


def push_bin(ring, topic: str, t_ns: int, raw, tail: bytes = b"") -> bool:
    if tail:
        raw = np.concatenate([np.asarray(raw, dtype=np.uint8).reshape(-1), np.frombuffer(tail, dtype=np.uint8)])
    return ring.push(TOPIC_ID[topic], t_ns, raw, BIN)


def push_miss(ring, loop: str, timer) -> bool:
    """Log one missed deadline of ``loop`` (a /loop_timing record of kind "miss") from its LoopTimer."""
    from kpid.daemon import timing as T

    rec = Record(TIMING_LOG)
    b = timer.b
    rec["loop"][0] = L.TIMED.index(loop)
    rec["tick"][0] = timer.tick
    rec["deadline_ns"][0] = timer.release + timer.period
    rec["start_ns"][0] = timer.start_ns
    rec["duration_ns"][0] = b[T.LAST_DUR]
    rec["slack_ns"][0] = b[T.LAST_SLACK]
    rec["period_ns"][0] = timer.period
    rec["missed"][0] = b[T.STALLS]
    return push_bin(ring, "/loop_timing", timer.start_ns, rec.raw)
