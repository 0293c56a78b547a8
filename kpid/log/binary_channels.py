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
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from kpid.log.cdr import CdrError, CdrType, Field

N = 29  # motors, G1 low-level order
PACKAGE = "kpid_msgs/msg"


@dataclass(frozen=True)
class Key:
    """One record key: its ``path`` in the dict (``("imu", "quat_wxyz")``), the CDR field (or string)
    holding it, and its ``kind``: ``f`` float(s), ``t`` temperatures (°C, 2 decimals), ``i`` int(s),
    ``b`` bool(s), ``s`` a string, ``n`` a string or ``None`` (written as an empty string)."""

    path: tuple[str, ...]
    field: str
    kind: str


def _floats(a: np.ndarray) -> Any:
    if a.ndim == 0:
        x = float(a)
        return x if math.isfinite(x) else None
    v = a.astype(np.float64)
    if np.isfinite(v).all():
        return v.tolist()
    return [x if math.isfinite(x) else None for x in v.tolist()]


def _temps(a: np.ndarray) -> list:
    return [x if x == x else None for x in np.round(a.astype(np.float64), 2).tolist()]


class DictCodec:
    """A JSON-like record <-> one CDR message of ``cdr`` (a ``present`` uint32 field first)."""

    def __init__(self, cdr: CdrType, keys: tuple[Key, ...]):
        if "present" not in cdr.dtype.names or len(keys) > 32:
            raise ValueError(f"{cdr.name}: a DictCodec needs a 'present' field and at most 32 keys")
        self.cdr, self.keys = cdr, keys
        self.bits = {k.path: 1 << i for i, k in enumerate(keys)}
        self.mask_all = (1 << len(keys)) - 1

    def encode(self, d: Mapping[str, Any]) -> bytes:
        """One record as a CDR message. Raises KeyError naming a key the type does not carry,
        ValueError/TypeError for a value of the wrong shape."""
        known = {k.path[0] for k in self.keys}
        extra = [k for k in d if k not in known]
        if extra:
            raise KeyError(f"{self.cdr.name} has no field for {', '.join(map(repr, extra))}")
        fixed = self.cdr.empty()
        strings: dict[str, str] = {}
        present = 0
        for i, k in enumerate(self.keys):
            v: Any = d
            there = True
            for p in k.path:
                there = isinstance(v, Mapping) and p in v
                v = v[p] if there else None
                if not there:
                    break
            if k.kind in "sn":
                if there and (v is not None or k.kind == "n"):
                    strings[k.field] = "" if v is None else str(v)
                    present |= 1 << i
                continue
            if v is None:
                if k.kind in "ft":
                    fixed[k.field] = np.nan
                continue
            present |= 1 << i
            a = np.asarray(v)
            if a.dtype.kind not in "biufO":
                raise TypeError(f"{self.cdr.name}.{k.field}: {a.dtype} values, expected numbers")
            fixed[k.field] = np.array(v, dtype=np.float64) if k.kind in "ft" else a  # None -> NaN
        fixed["present"] = present
        return self.cdr.pack(fixed, strings)

    def decode(self, data: bytes | memoryview) -> dict[str, Any]:
        """The record a message holds (the keys it was written with). Raises :class:`CdrError`."""
        fixed, strings = self.cdr.unpack(data)
        present = int(fixed["present"])
        out: dict[str, Any] = {}
        for i, k in enumerate(self.keys):
            if not present & (1 << i):
                continue
            if k.kind in "sn":
                v: Any = strings.get(k.field, "")
                if k.kind == "n" and not v:
                    v = None
            else:
                a = fixed[k.field]
                if k.kind == "f":
                    v = _floats(a)
                elif k.kind == "t":
                    v = _temps(a)
                elif k.kind == "b":
                    v = bool(a) if a.ndim == 0 else (a != 0).tolist()
                else:
                    v = int(a) if a.ndim == 0 else a.astype(np.int64).tolist()
            node = out
            for p in k.path[:-1]:
                node = node.setdefault(p, {})
            node[k.path[-1]] = v
        return out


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
        _f32("temperature_c", N, "winding temperatures [degC] (MotorState_.temperature[1]; NaN unknown)"),
        _f32("casing_temperature_c", N, "casing temperatures [degC] (MotorState_.temperature[0]; NaN unknown)"),
        _f32("imu_quat_wxyz", 4, "pelvis attitude, pelvis -> gravity-aligned world (w, x, y, z)"),
        _f32("imu_gyro_rad_s", 3, "pelvis angular velocity, pelvis frame [rad/s]"),
        _f32("imu_accel_m_s2", 3, "pelvis specific force, pelvis frame [m/s^2]"),
        Field("tick", "uint32", 1, "LowState_.tick or the simulated tick"),
        Field("mode_machine", "uint32", 1, "LowState_.mode_machine"),
        Field("motor_status_bits", "uint32", N, "MotorState_.motorstate (0x200 winding overheating)"),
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
    Key(("temperature_c",), "temperature_c", "t"), Key(("casing_temperature_c",), "casing_temperature_c", "t"),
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

__all__ = ["CODECS", "BY_SCHEMA", "CdrError", "DictCodec", "Key", "LOWCMD", "LOWSTATE", "REFERENCE"]
