"""The log's 500 Hz channels in CDR: ``/lowstate``, ``/lowcmd``, ``/reference/left|right``.

At 500 Hz these three carry ~90 % of a JSON log's bytes (the floats written out in decimal).
With ``[logging] high_rate = "cdr"`` (the default) they are CDR messages with a ROS 2 ``.msg``
schema (:mod:`kpid.log.cdr`): float32 numbers (the G1's own precision: its ``LowState_`` and
``LowCmd_`` carry float32), nothing else changed. Each record keeps the JSON record's keys
(:class:`DictCodec` maps them, nested ``imu`` included); a ``present`` bitmask says which optional
keys the producer wrote, so a decoded record has exactly the keys it was written with. Non-finite
numbers are NaN on the wire and ``None`` once decoded (as JSON's ``null``); temperatures keep
their 0.01 °C resolution.

Why CDR with ``ros2msg`` rather than protobuf: Foxglove, the ``mcap`` CLI and ``@mcap/core`` read
it, ``mcap-ros2-support`` decodes it in Python without kpid, it is the wire format of the G1's
own DDS messages, and a fixed layout encodes with a few numpy assignments (no per-number work,
no generated code, no extra dependency).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from kpid.log.cdr import CdrError, CdrType, Field

N = 29  # motors, G1 low-level order
PACKAGE = "kpid_msgs/msg"


@dataclass(frozen=True)
class Key:
    """One record key: its ``path`` in the dict (``("imu", "quat_wxyz")``), the CDR field (or string)
    holding it, and its ``kind``: ``f`` float(s), ``t`` temperatures (°C in the record, int16
    centi-degrees on the wire), ``i`` int(s),
    ``b`` bool(s), ``s`` a string, ``n`` a string or ``None`` (written as an empty string)."""

    path: tuple[str, ...]
    field: str
    kind: str


_NAN = float("nan")
#: a temperature not known (the simulator's casing), in the int16 centi-degree fields
UNKNOWN_CC = -32768


def _finite_or_none(vals) -> list:
    return [x if math.isfinite(x) else None for x in vals]


def centi(x: Any) -> int:
    """A temperature [°C] (None or NaN: unknown) as the int16 centi-degrees of the CDR field."""
    if x is None or math.isnan(x):
        return UNKNOWN_CC
    return max(-32767, min(32767, round(float(x) * 100)))


class DictCodec:
    """A JSON-like record <-> one CDR message of ``cdr`` (which has a ``present`` uint32 field).

    Encoding and decoding go through the type's flat value tuple (``struct``), never numpy: a
    record of Python lists (what the lockstep logs) costs a few microseconds either way."""

    def __init__(self, cdr: CdrType, keys: tuple[Key, ...]):
        if "present" not in cdr.offsets or len(keys) > 32:
            raise ValueError(f"{cdr.name}: a DictCodec needs a 'present' field and at most 32 keys")
        self.cdr, self.keys = cdr, keys
        self.bits = {k.path: 1 << i for i, k in enumerate(keys)}
        self.mask_all = (1 << len(keys)) - 1
        self._top = frozenset(k.path[0] for k in keys)
        self._present_at = cdr.slices["present"][0]
        # per key: (bit, path, kind, field, first value index, count); strings have index -1
        self._plan = tuple((1 << i, k.path, k.kind, k.field, *(cdr.slices[k.field] if k.kind not in "sn" else (-1, 0)))
                           for i, k in enumerate(keys))
        defaults = [0] * cdr.n_values
        for f in cdr.fields:
            if f.type.startswith("float"):
                i0, n = cdr.slices[f.name]
                defaults[i0:i0 + n] = [_NAN] * n
            elif f.type == "bool":
                i0, n = cdr.slices[f.name]
                defaults[i0:i0 + n] = [False] * n
        self._defaults = defaults

    def encode(self, d: Mapping[str, Any]) -> bytes:
        """One record as a CDR message. Raises KeyError naming a key the type does not carry,
        ValueError/TypeError for a value of the wrong shape or kind."""
        for k in d:
            if k not in self._top:
                raise KeyError(f"{self.cdr.name} has no field for {k!r}")
        vals = list(self._defaults)
        strings: dict[str, str] = {}
        present = 0
        for bit, path, kind, field_, i0, n in self._plan:
            if len(path) == 1:
                v: Any = d.get(path[0], _MISSING)
            else:
                v = d
                for p in path:
                    try:
                        v = v[p]
                    except (KeyError, TypeError, IndexError):
                        v = _MISSING
                        break
            if v is _MISSING:
                continue
            if i0 < 0:  # a string
                if v is not None or kind == "n":
                    strings[field_] = "" if v is None else str(v)
                    present |= bit
                continue
            if v is None:
                continue
            present |= bit
            if n == 1:
                vals[i0] = centi(v) if kind == "t" else v
                continue
            if hasattr(v, "tolist"):
                v = v.tolist()
            if len(v) != n:
                raise ValueError(f"{self.cdr.name}.{field_}: {len(v)} values, expected {n}")
            if kind == "t":
                if None in v:
                    v = [UNKNOWN_CC] * n if v.count(None) == n else [UNKNOWN_CC if x is None else centi(x) for x in v]
                else:
                    try:
                        v = [round(x * 100) for x in v]  # whole centi-degrees (NaN: ValueError)
                    except (ValueError, TypeError, OverflowError):
                        v = [centi(x) for x in v]
            elif kind == "f" and None in v:
                v = [_NAN if x is None else x for x in v]
            vals[i0:i0 + n] = v
        vals[self._present_at] = present
        try:
            return self.cdr.pack_values(vals, strings)
        except (struct.error, TypeError) as exc:
            bad = next((f"{f} ({type(vals[j]).__name__} {vals[j]!r:.40})" for _b, _p, _k, f, i0, n in self._plan
                        if i0 >= 0 for j in range(i0, i0 + n) if not isinstance(vals[j], (int, float))), "")
            raise TypeError(f"{self.cdr.name}: cannot encode {bad or 'a value'}: {exc}") from None

    def decode(self, data: bytes | memoryview) -> dict[str, Any]:
        """The record a message holds (the keys it was written with). Raises :class:`CdrError`."""
        vals, strings = self.cdr.unpack_values(data)
        present = vals[self._present_at]
        out: dict[str, Any] = {}
        for bit, path, kind, field_, i0, n in self._plan:
            if not present & bit:
                continue
            if i0 < 0:
                v: Any = strings.get(field_, "")
                if kind == "n" and not v:
                    v = None
            elif n == 1:
                v = vals[i0]
                if kind == "f" and not math.isfinite(v):
                    v = None
            else:
                sl = vals[i0:i0 + n]
                if kind == "f":
                    t = sum(sl)
                    v = list(sl) if t - t == 0 else _finite_or_none(sl)
                elif kind == "t":
                    v = [x / 100 if x != UNKNOWN_CC else None for x in sl]  # x / 100: the double nearest x.xx
                else:
                    v = list(sl)
            if len(path) == 1:
                out[path[0]] = v
            else:
                node = out
                for p in path[:-1]:
                    node = node.setdefault(p, {})
                node[path[-1]] = v
        return out


_MISSING = object()


def _f32(name: str, n: int, doc: str) -> Field:
    return Field(name, "float32", n, doc)


LOWSTATE = CdrType(
    f"{PACKAGE}/LowState",
    [
        Field("t_ns", "int64", 1, "when the backend read it, on the daemon's clock [ns]"),
        Field("present", "uint32", 1, "bit i set: the record's key i was written (kpid.log.binary_channels)"),
        _f32("q", N, "joint positions [rad], G1 motor order"),
        _f32("dq", N, "joint velocities [rad/s]"),
        _f32("ddq", N, "joint accelerations [rad/s^2]"),
        _f32("tau_est", N, "motor torque estimates [N m]"),
        _f32("imu_quat_wxyz", 4, "pelvis attitude, pelvis -> gravity-aligned world (w, x, y, z)"),
        _f32("imu_gyro_rad_s", 3, "pelvis angular velocity, pelvis frame [rad/s]"),
        _f32("imu_accel_m_s2", 3, "pelvis specific force, pelvis frame [m/s^2]"),
        Field("tick", "uint32", 1, "LowState_.tick or the simulated tick"),
        Field("mode_machine", "uint32", 1, "LowState_.mode_machine"),
        Field("motor_status_bits", "uint32", N, "MotorState_.motorstate (0x200 winding overheating)"),
        Field("temperature_cc", "int16", N, "winding temperatures [0.01 degC] (MotorState_.temperature[1]; "
              "-32768 unknown)"),
        Field("casing_temperature_cc", "int16", N, "casing temperatures [0.01 degC] (MotorState_.temperature[0]; "
              "-32768 unknown)"),
        Field("motor_mode", "uint8", N, "motor modes (1 enabled)"),
        Field("motor_fault", "bool", N, "the driver reports a fault"),
    ],
    doc="kpid /lowstate: the robot's (or simulated) low-level state as the backend read it.",
)
LOWSTATE_KEYS = (
    Key(("tick",), "tick", "i"), Key(("q",), "q", "f"), Key(("dq",), "dq", "f"), Key(("ddq",), "ddq", "f"),
    Key(("tau_est",), "tau_est", "f"), Key(("imu", "quat_wxyz"), "imu_quat_wxyz", "f"),
    Key(("imu", "gyro_rad_s"), "imu_gyro_rad_s", "f"), Key(("imu", "acc_m_s2"), "imu_accel_m_s2", "f"),
    Key(("mode_machine",), "mode_machine", "i"), Key(("t_ns",), "t_ns", "i"), Key(("motor_mode",), "motor_mode", "i"),
    Key(("motor_fault",), "motor_fault", "b"), Key(("motor_status_bits",), "motor_status_bits", "i"),
    Key(("temperature_c",), "temperature_cc", "t"), Key(("casing_temperature_c",), "casing_temperature_cc", "t"),
)

LOWCMD = CdrType(
    f"{PACKAGE}/LowCmd",
    [
        Field("seq", "int64", 1, "the impedance process' command number"),
        Field("present", "uint32", 1, "bit i set: the record's key i was written"),
        _f32("q", N, "position targets [rad]"),
        _f32("dq", N, "velocity targets [rad/s]"),
        _f32("tau", N, "feedforward torques sent, after the clamp [N m]"),
        _f32("kp", N, "driver position gains [N m/rad]"),
        _f32("kd", N, "driver velocity gains [N m s/rad]"),
        _f32("tau_requested", N, "host torques before the clamp [N m]"),
        Field("mode_machine", "uint32", 1, "mode_machine written into LowCmd_"),
        Field("mode", "uint8", N, "motor modes (1 enabled)"),
        Field("clamped", "bool", N, "the motor's torque hit its limit"),
        Field("damping", "bool", 1, "the damping command"),
    ],
    strings=("daemon_mode",),
    doc="kpid /lowcmd: the command to the motor drivers: tau + kp (q - q_meas) + kd (dq - dq_meas).",
)
LOWCMD_KEYS = (
    Key(("q",), "q", "f"), Key(("dq",), "dq", "f"), Key(("tau",), "tau", "f"), Key(("kp",), "kp", "f"),
    Key(("kd",), "kd", "f"), Key(("mode",), "mode", "i"), Key(("mode_machine",), "mode_machine", "i"),
    Key(("tau_requested",), "tau_requested", "f"), Key(("clamped",), "clamped", "b"),
    Key(("damping",), "damping", "b"), Key(("daemon_mode",), "daemon_mode", "s"), Key(("seq",), "seq", "i"),
)

REFERENCE = CdrType(
    f"{PACKAGE}/PalmReference",
    [
        Field("present", "uint32", 1, "bit i set: the record's key i was written"),
        _f32("pos_m", 3, "conditioned reference position, world frame [m]"),
        _f32("quat_wxyz", 4, "conditioned reference orientation, palm -> world (w, x, y, z)"),
        _f32("twist", 6, "reference twist [vx vy vz m/s, wx wy wz rad/s]"),
        _f32("phase", 1, "phase s of the motion core"),
        _f32("rho", 1, "phase-rate scale in use"),
        _f32("nominal_pos_m", 3, "nominal reference position [m]"),
        _f32("nominal_quat_wxyz", 4, "nominal reference orientation (w, x, y, z)"),
        _f32("palm_pos_m", 3, "measured palm position [m]"),
        _f32("lead_m", 1, "lead of the reference over the palm [m]"),
        _f32("gate", 1, "progress gate in [0, 1]"),
    ],
    strings=("hand", "motion", "contract_id"),
    doc="kpid /reference/<hand>: the palm reference the impedance law tracks.",
)
REFERENCE_KEYS = (
    Key(("hand",), "hand", "s"), Key(("pos_m",), "pos_m", "f"), Key(("quat_wxyz",), "quat_wxyz", "f"),
    Key(("twist",), "twist", "f"), Key(("phase",), "phase", "f"), Key(("rho",), "rho", "f"),
    Key(("nominal_pos_m",), "nominal_pos_m", "f"), Key(("nominal_quat_wxyz",), "nominal_quat_wxyz", "f"),
    Key(("motion",), "motion", "s"), Key(("contract_id",), "contract_id", "n"),
    Key(("palm_pos_m",), "palm_pos_m", "f"), Key(("lead_m",), "lead_m", "f"), Key(("gate",), "gate", "f"),
)

#: topic -> its codec (the binary channels; every other channel is JSON)
CODECS: dict[str, DictCodec] = {
    "/lowstate": DictCodec(LOWSTATE, LOWSTATE_KEYS),
    "/lowcmd": DictCodec(LOWCMD, LOWCMD_KEYS),
    "/reference/left": DictCodec(REFERENCE, REFERENCE_KEYS),
    "/reference/right": DictCodec(REFERENCE, REFERENCE_KEYS),
}
#: schema name -> codec (what a reader uses: the channel's schema names the type)
BY_SCHEMA: dict[str, DictCodec] = {c.cdr.name: c for c in CODECS.values()}

__all__ = ["BY_SCHEMA", "CODECS", "LOWCMD", "LOWSTATE", "REFERENCE", "CdrError", "DictCodec", "Key"]
