"""The mode-and-safety machine: modes, faults, the limits below every controller, contract progress.

One pure object (no I/O, no clock reads: time comes in, events go out to an outbox) that the
daemon's impedance process and the lockstep simulator both run every control tick, so a
simulated result is what the robot's own rules allow (:class:`kpid.runtime.guarded.GuardedKernel`
wires it to the arm kernel).

Modes (:class:`Mode`, the wire's ``idle``/``hold``/``active``/``fault``):

- ``idle``: arms damped. ``enable`` → ``hold`` (at the measured pose).
- ``hold``: the kernel holds a pose with default θ. A contract applied → ``active``.
- ``active``: a contract runs. Completed or timed out, or a ``hold`` command → ``hold``.
- ``fault``: arms damped until ``reset``, which is refused while a cause persists; → ``hold``.

``stop`` damps the arms from ``hold``/``active`` (→ ``idle``).

Faults (:class:`Fault`, their codes are the ``fault_code`` the daemon publishes and their texts
the ``code`` of a ``fault`` event) are tripped from ``hold``/``active`` by the checks of
:meth:`SafetyMachine.step`, in this order: stale LowState, what the control tick itself
reported (non-finite robot state or command, a kernel error), a torque clamp saturated longer
than ``clamp_saturation_s``, a palm faster than ``max_palm_speed_m_s``, a motor fault bit, an
arm joint faster than ``max_joint_speed_rad_s``, a non-finite wrench estimate, a calibrated
estimate above ``max_wrench_n``. A fault from outside the tick (a loop process that died or went
silent) trips from any mode: :meth:`SafetyMachine.external_fault`.

Every tick, in every mode, the machine also records which causes are present now
(:attr:`SafetyMachine.causes`); ``enable`` and ``reset`` are refused while one is (an
over-speed arm, a stale or non-finite state, a motor fault bit, an over-limit or non-finite
wrench estimate, an outside fault still reported). Clamp saturation, a non-finite command and
a kernel error are about the command, which damping replaces: they do not block a reset.

Warnings (not faults, in every mode): ``warning`` with cause ``motor_temperature`` once when an
arm motor's winding temperature reaches ``motor_temp_warn_c``, cause ``casing_temperature`` when
its casing reaches ``casing_temp_warn_c``; each re-armed when it has cooled
:data:`TEMP_WARN_REARM_C` below. Temperature faults (``motor overheat``): a winding at or above
``motor_temp_fault_c`` or a casing at or above ``casing_temp_fault_c``, before Unitree's own
protection would make the motor passive (winding above 120 °C, casing above 85 °C:
unitree_sdk2 ``include/unitree/robot/g1/common/terminations.hpp``); it persists until the motor has
cooled :data:`TEMP_WARN_REARM_C` below the fault level. The robot's drivers may also cut a motor
off themselves and report a motor fault bit, which trips ``motor fault`` as above (checked first).

The robot's variant (``model mismatch``): with ``mode_machines`` given, a LowState whose
``mode_machine`` the loaded model does not describe is a persistent cause (enable is refused, a
controlling mode faults), the reason naming both (:data:`MODE_MACHINE_TEXT`).

Contract progress (``active``): ``completed`` when the duration has elapsed or every moving
hand's motion has ended (open-ended hold/stream contracts never complete by themselves);
``stalled`` with cause ``timeout`` after ``timeout_s`` (→ ``hold``); ``stalled`` with cause
``tracking`` once when progress has not moved (by :data:`PROGRESS_EPS`) for ``stall_s`` while a
moving hand's reference is held back (its phase rate, ρ times the lead gate, below
:data:`GATE_CLOSED`) (the contract keeps running; :attr:`SafetyMachine.stalls` counts them, and a
stage loop revises the stage); ``stalled`` with cause ``stream_stale`` when a
streamed hand's targets go stale.

Every transition is an event in :attr:`SafetyMachine.outbox` as ``(kind, contract_id, reason,
detail)``; the runtime drains it, stamps the time and publishes (the daemon) or records (the
lockstep). The action a runtime must take on the kernel is the return value (:class:`Action`).
"""

from __future__ import annotations

import math
from enum import IntEnum

import numpy as np

from kpid.kernel.types import HANDS
from kpid.motor_order import ARMS_IDX
from kpid.kernel.safety_params import SafetyParams  # noqa: F401 - defined apart (no numpy for kpid.config), re-exported

#: The default of ``[safety] stall_s``: progress unchanged this long [s] with a closed lead gate
#: is a ``stalled`` (tracking) event.
STALL_S = 2.0
#: Phase rate (ρ times the lead gate, 1 = nominal) below which a moving hand's reference counts
#: as held back: by its lead bound, or by the adaptation's ρ.
GATE_CLOSED = 0.05
#: Progress must grow by more than this (0.2 % of the stage) to count as moving: a held-back
#: reference still creeps (the lead gate's exponential approach, a small ρ).
PROGRESS_EPS = 2e-3
#: A motor temperature warning re-arms when the motor has cooled this much below the warning level [K]
#: (the 90 °C / 85 °C hysteresis of a public G1 deploy stack's warning).
TEMP_WARN_REARM_C = 5.0

#: The G1's documented motor status bits (``MotorState_.motorstate``; Unitree G1 developer docs,
#: "Common mistakes and definitions", motor status information), for fault reasons.
MOTOR_STATUS_TEXT: dict[int, str] = {
    0x1: "overcurrent", 0x2: "transient overvoltage", 0x4: "sustained overvoltage", 0x8: "transient undervoltage",
    0x10: "chip overheating", 0x20: "MOS overheating", 0x40: "MOS temperature anomaly", 0x80: "shell overheating",
    0x100: "shell temperature anomaly", 0x200: "winding overheating", 0x400: "rotor encoder 1 error",
    0x800: "rotor encoder 2 error", 0x1000: "output encoder error", 0x2000: "calibration/BOOT data error",
    0x4000: "abnormal reset", 0x8000: "motor locked", 0x10000: "chip validation error",
    0x20000: "calibration mode warning", 0x40000: "communication verification error", 0x80000: "driver version too low",
}


#: ``LowState_.mode_machine`` of the G1 variants (github.com/unitreerobotics/unitree_ros,
#: robots/g1_description/README.md, the table of MJCF/URDF files and their ``mode_machine``).
MODE_MACHINE_TEXT: dict[int, str] = {
    1: "G1 23-DoF (deprecated model)", 2: "G1 29-DoF (deprecated model)", 3: "G1 29-DoF waist locked (deprecated model)",
    4: "G1 23-DoF rev 1.0", 5: "G1 29-DoF rev 1.0", 6: "G1 29-DoF waist locked rev 1.0", 9: "G1 dual arm",
    10: "G1 23-DoF (hip gears 22.5/22.5)", 11: "G1 29-DoF (hip gears 22.5/22.5, 4010 wrists)",
    12: "G1 29-DoF waist locked (hip gears 22.5/22.5, 4010 wrists)", 13: "G1 29-DoF (5010 wrists)",
    14: "G1 29-DoF waist locked (5010 wrists)", 15: "G1 29-DoF (hip gears 22.5/22.5, 5010 wrists)",
    16: "G1 29-DoF waist locked (hip gears 22.5/22.5, 5010 wrists)",
}


def mode_machine_text(mm: int) -> str:
    """``"6 (G1 29-DoF waist locked rev 1.0)"``-style text of a mode_machine value."""
    return f"{mm} ({MODE_MACHINE_TEXT.get(mm, 'not in Unitree’s table')})"


def motor_status_text(bits: int) -> str:
    """``"0x200 winding overheating"``-style text of a motorstate value (unknown bits as hex only)."""
    names = [t for b, t in MOTOR_STATUS_TEXT.items() if bits & b]
    return f"0x{bits:x}" + (" " + ", ".join(names) if names else "")


class Mode(IntEnum):
    """Daemon modes; the values are the codes the daemon's shared memory and logs carry."""

    IDLE = 0
    HOLD = 1
    ACTIVE = 2
    FAULT = 3

    @property
    def label(self) -> str:
        """The wire name (``kpid.wire.MODES``)."""
        return self.name.lower()


class Fault(IntEnum):
    """Fault causes; the values are the daemon's ``fault_code``; :attr:`text` the event's ``code``."""

    PROCESS_DIED = 1
    PROCESS_SILENT = 2
    STALE_STATE = 3
    NON_FINITE_STATE = 4
    NON_FINITE_COMMAND = 5
    CLAMP_SATURATED = 6
    PALM_SPEED = 7
    JOINT_SPEED = 8
    WRENCH_LIMIT = 9
    KERNEL = 10
    NON_FINITE_WRENCH = 11
    MOTOR_FAULT = 12
    MOTOR_OVERHEAT = 13
    MODEL_MISMATCH = 14

    @property
    def text(self) -> str:
        return _FAULT_TEXT[self]

    @classmethod
    def from_text(cls, text: str) -> "Fault":
        """The fault whose :attr:`text` is ``text`` (KERNEL for an unknown text)."""
        return _FAULT_BY_TEXT.get(text, cls.KERNEL)


_FAULT_TEXT = {
    Fault.PROCESS_DIED: "process died",
    Fault.PROCESS_SILENT: "process silent",
    Fault.STALE_STATE: "stale LowState",
    Fault.NON_FINITE_STATE: "non-finite robot state",
    Fault.NON_FINITE_COMMAND: "non-finite command",
    Fault.CLAMP_SATURATED: "torque clamp saturated",
    Fault.PALM_SPEED: "palm speed limit",
    Fault.JOINT_SPEED: "joint speed limit",
    Fault.WRENCH_LIMIT: "wrench limit",
    Fault.KERNEL: "kernel fault",
    Fault.NON_FINITE_WRENCH: "non-finite wrench estimate",
    Fault.MOTOR_FAULT: "motor fault",
    Fault.MOTOR_OVERHEAT: "motor overheat",
    Fault.MODEL_MISMATCH: "model mismatch",
}
_FAULT_BY_TEXT = {v: k for k, v in _FAULT_TEXT.items()}

#: Causes that damping does not remove by itself: while one is present, enable/reset are refused.
PERSISTENT: frozenset[Fault] = frozenset({
    Fault.PROCESS_DIED, Fault.PROCESS_SILENT, Fault.STALE_STATE, Fault.NON_FINITE_STATE, Fault.PALM_SPEED,
    Fault.JOINT_SPEED, Fault.WRENCH_LIMIT, Fault.NON_FINITE_WRENCH, Fault.MOTOR_FAULT, Fault.MOTOR_OVERHEAT,
    Fault.MODEL_MISMATCH,
})


class Action(IntEnum):
    """What the runtime must do to the kernel after a machine call."""

    NONE = 0
    ENABLE = 1  # start holding at the measured pose (fresh references, default θ)
    HOLD = 2  # end the contract, hold at the current reference (default θ)
    DAMP = 3  # damping command from this tick on (idle or fault); the contract ends


class Observation:
    """What the machine looks at in one tick (filled in place by the runtime; no allocation).

    ``state_age_s``: age of the newest LowState (inf without one); ``state_finite``: its q, dq
    and attitude are finite; ``tick_fault``/``tick_reason``: what the control tick reported
    (``None`` = it wrote its command); ``clamped``: a torque clamp of that command saturated
    (``clamped_motor``: one such motor's name);
    ``palm_speed_m_s``/``wrench_n``: per hand (HANDS order) the palm's linear speed and the
    estimated force norm; ``wrench_calibrated``: the estimate's bias is calibrated (the wrench
    limit applies only then); ``joint_speed_rad_s``: the fastest arm joint; ``motor_fault``:
    the LowState's per-motor fault flags (29,) and ``motor_names`` their names;
    ``motor_status_bits``: the LowState's motorstate values (29,; 0 where unknown), named in the
    fault reason; ``arm_temp_c``: the arm motors' winding temperatures [°C] (NaN = unknown),
    ``arm_casing_temp_c`` their casing temperatures, motors ``arm_temp_idx`` (motor indices, G1
    order; default both arms, ``kpid.motor_order.ARMS_IDX``); ``mode_machine``: the LowState's (-1
    unknown).

    Contract progress (``active`` only): ``elapsed_s`` since it was applied, ``motion_done``,
    ``progress`` in [0, 1], ``lagging_hand`` (a moving hand whose reference is held back, or
    ``None``) and ``stream_stale`` per hand.
    """

    __slots__ = ("state_age_s", "state_finite", "tick_fault", "tick_reason", "clamped", "clamped_motor", "palm_speed_m_s",
                 "joint_speed_rad_s", "wrench_n", "wrench_calibrated", "motor_fault", "motor_names",
                 "motor_status_bits", "arm_temp_c", "arm_casing_temp_c", "arm_temp_idx", "mode_machine", "elapsed_s",
                 "motion_done", "progress", "lagging_hand", "stream_stale")

    def __init__(self, motor_names: tuple[str, ...] = (), arm_temp_idx: tuple[int, ...] = ARMS_IDX):
        self.state_age_s = math.inf
        self.state_finite = True
        self.tick_fault: Fault | None = None
        self.tick_reason = ""
        self.clamped = False
        self.clamped_motor = ""  # a motor whose clamp saturated this tick (its name), when ``clamped``
        self.palm_speed_m_s = [0.0, 0.0]
        self.joint_speed_rad_s = 0.0
        self.wrench_n = [0.0, 0.0]
        self.wrench_calibrated = False
        self.motor_fault = np.zeros(len(motor_names) or 29, dtype=bool)
        self.motor_names = motor_names
        self.motor_status_bits = np.zeros(self.motor_fault.size, dtype=np.uint32)
        self.arm_temp_idx = tuple(int(i) for i in arm_temp_idx)
        self.arm_temp_c = np.full(len(self.arm_temp_idx), np.nan)
        self.arm_casing_temp_c = np.full(len(self.arm_temp_idx), np.nan)
        self.mode_machine = -1
        self.elapsed_s = 0.0
        self.motion_done = False
        self.progress = 0.0
        self.lagging_hand: str | None = None
        self.stream_stale = [False, False]


class ContractInfo:
    """The running contract as the machine needs it."""

    __slots__ = ("contract_id", "duration_s", "timeout_s", "open_ended", "streams")

    def __init__(self, contract_id: str, duration_s: float | None, timeout_s: float | None, open_ended: bool,
                 streams: tuple[bool, bool] = (False, False)):
        self.contract_id = contract_id
        self.duration_s = duration_s
        self.timeout_s = timeout_s
        self.open_ended = open_ended
        self.streams = streams


class SafetyMachine:
    """Modes, faults and contract progress (see the module docstring)."""

    def __init__(self, params: SafetyParams, mode: Mode = Mode.IDLE, fault_reason: str = "",
                 mode_machines: tuple[int, ...] | None = None, model_name: str = "the loaded model"):
        self.p = params
        #: the robot variants the model describes (None: not checked); ``model_name`` for reasons
        self.mode_machines = None if mode_machines is None else frozenset(int(m) for m in mode_machines)
        self.model_name = model_name
        self.mode = Mode(mode)
        self.mode_seq = 0
        self.mode_since_s = 0.0
        self.fault: Fault | None = None
        self.fault_reason = fault_reason
        #: causes present at the last observation: Fault -> reason (only persistent ones are kept)
        self.causes: dict[Fault, str] = {Fault.STALE_STATE: "no LowState yet"}
        #: a fault raised from outside the tick that is still reported (e.g. the supervisor's)
        self.external: tuple[Fault, str] | None = None
        self.contract: ContractInfo | None = None
        self.outbox: list[tuple[str, str | None, str, dict]] = []
        self._clamp_since: float | None = None
        self._progress_last = -1.0
        self._progress_t = 0.0
        self._stall_reported = False
        self._stream_stale = [False, False]
        #: tracking stalls reported for the running contract (0 after each ``applied``)
        self.stalls = 0
        #: per watched motor (Observation.arm_temp_idx order): its winding / casing warning has been given
        self._temp_warned: list[bool] | None = None
        self._n_warned = 0
        self._casing_warned: list[bool] | None = None
        self._n_casing_warned = 0
        #: the hottest watched winding and casing this tick: (°C, index in arm_temp_idx; -1 none known)
        self._hot_winding = (math.nan, -1)
        self._hot_casing = (math.nan, -1)

    # -- outbox --------------------------------------------------------------------------------
    def _emit(self, kind: str, reason: str, detail: dict | None = None, contract_id: str | None = None) -> None:
        self.outbox.append((kind, contract_id, reason, detail or {}))

    def drain(self) -> list[tuple[str, str | None, str, dict]]:
        out, self.outbox = self.outbox, []
        return out

    @property
    def contract_id(self) -> str | None:
        return None if self.contract is None else self.contract.contract_id

    def _set_mode(self, mode: Mode, t: float, reason: str) -> None:
        old = self.mode
        if mode == old:
            return
        self.mode = mode
        self.mode_seq += 1
        self.mode_since_s = t
        self._emit("mode_changed", reason, {"from": old.label, "to": mode.label}, self.contract_id)

    def _end_contract(self) -> None:
        self.contract = None
        self._clamp_since = None

    # -- causes --------------------------------------------------------------------------------
    def _violations(self, t: float, obs: Observation, controlling: bool) -> list[tuple[Fault, str]]:
        """The limits violated by ``obs``, in check order (strings built only for violations)."""
        p = self.p
        out: list[tuple[Fault, str]] = []
        if obs.state_age_s > p.stale_state_s:
            out.append((Fault.STALE_STATE, "no LowState yet" if math.isinf(obs.state_age_s) else
                        f"LowState is {obs.state_age_s * 1e3:.1f} ms old (limit {p.stale_state_s * 1e3:.0f} ms)"))
            return out  # nothing else about an old state is worth judging
        if not obs.state_finite:
            out.append((Fault.NON_FINITE_STATE, "non-finite robot state"))
        mm = self.mode_machines
        if mm is not None and obs.mode_machine >= 0 and obs.mode_machine not in mm:
            out.append((Fault.MODEL_MISMATCH, f"the robot reports mode_machine {mode_machine_text(obs.mode_machine)}; "
                        f"{self.model_name} describes " + ", ".join(mode_machine_text(m) for m in sorted(mm))
                        + " ([model] mode_machines)"))
        if controlling and obs.tick_fault is not None and obs.tick_fault != Fault.NON_FINITE_STATE:
            out.append((obs.tick_fault, obs.tick_reason or obs.tick_fault.text))
        if controlling and obs.clamped:
            if self._clamp_since is None:
                self._clamp_since = t
            elif t - self._clamp_since > p.clamp_saturation_s:
                what = f" ({obs.clamped_motor})" if obs.clamped_motor else ""
                out.append((Fault.CLAMP_SATURATED, f"a torque clamp saturated for more than {p.clamp_saturation_s:g} s{what}"))
        elif controlling:
            self._clamp_since = None
        for i, h in enumerate(HANDS):
            sp = obs.palm_speed_m_s[i]
            if sp > p.max_palm_speed_m_s:
                out.append((Fault.PALM_SPEED, f"{h} palm speed {sp:.2f} m/s > {p.max_palm_speed_m_s:g} m/s"))
                break
        if obs.motor_fault.any():  # any motor: an arm one stops the arms, a leg one means the robot is unsafe
            bad = np.flatnonzero(obs.motor_fault)
            names = obs.motor_names
            bits = obs.motor_status_bits

            def one(i: int) -> str:
                b = int(bits[i]) if i < bits.size else 0
                return (f"{names[i]} ({i})" if i < len(names) else str(i)) + (f" [{motor_status_text(b)}]" if b else "")

            txt = ", ".join(one(int(i)) for i in bad[:6])
            out.append((Fault.MOTOR_FAULT, f"the robot reports a motor fault: {txt}" + (" …" if bad.size > 6 else "")))
        hot = self._overheat(obs)
        if hot is not None:
            out.append((Fault.MOTOR_OVERHEAT, hot))
        if obs.joint_speed_rad_s > p.max_joint_speed_rad_s:
            out.append((Fault.JOINT_SPEED,
                        f"arm joint speed {obs.joint_speed_rad_s:.1f} rad/s > {p.max_joint_speed_rad_s:g} rad/s"))
        for i, h in enumerate(HANDS):
            n = obs.wrench_n[i]
            if not math.isfinite(n):
                out.append((Fault.NON_FINITE_WRENCH, f"{h} wrench estimate is not finite"))
                break
            if obs.wrench_calibrated and n > p.max_wrench_n:
                out.append((Fault.WRENCH_LIMIT, f"{h} estimated force {n:.0f} N > {p.max_wrench_n:g} N"))
                break
        return out

    def _record_causes(self, violations: list[tuple[Fault, str]]) -> None:
        c = self.causes
        c.clear()
        for code, reason in violations:
            if code in PERSISTENT:
                c.setdefault(code, reason)
        if self.external is not None:
            c.setdefault(*self.external)

    def blocking_cause(self) -> str | None:
        """The first cause that refuses enable/reset now, as ``"<fault text>: <reason>"``, or None."""
        for code, reason in self.causes.items():
            return f"{code.text}: {reason}" if reason != code.text else reason
        return None

    # -- the tick ------------------------------------------------------------------------------
    def step(self, t: float, obs: Observation) -> Action:
        """One control tick's checks and (``active``) progress. Call after the control tick, in every
        mode (in ``idle``/``fault`` it only records the causes present)."""
        controlling = self.mode in (Mode.HOLD, Mode.ACTIVE)
        self._temperatures(obs)
        v = self._violations(t, obs, controlling)
        self._record_causes(v)
        if not controlling:
            return Action.NONE
        if v:
            code, reason = v[0]
            self.trip(t, code, reason)
            return Action.DAMP
        if self.mode == Mode.ACTIVE and self.contract is not None:
            return self._progress(t, obs)
        return Action.NONE

    def _temperatures(self, obs: Observation) -> None:
        """``warning`` events the first time an arm motor's winding reaches ``motor_temp_warn_c`` (cause
        ``motor_temperature``) or its casing ``casing_temp_warn_c`` (cause ``casing_temperature``);
        re-armed once it has cooled :data:`TEMP_WARN_REARM_C` below. Unknown (NaN) temperatures never
        warn. Also notes the hottest winding and casing for the overheat fault."""
        p = self.p
        self._hot_winding = self._warn(obs, obs.arm_temp_c, p.motor_temp_warn_c, "_temp_warned", "_n_warned",
                                       "motor_temperature", "winding")
        self._hot_casing = self._warn(obs, obs.arm_casing_temp_c, p.casing_temp_warn_c, "_casing_warned",
                                      "_n_casing_warned", "casing_temperature", "casing")

    def _warn(self, obs: Observation, arr: np.ndarray, warn: float, warned_attr: str, n_attr: str, cause: str,
              part: str) -> tuple[float, int]:
        hottest = float(np.fmax.reduce(arr)) if arr.size else math.nan  # NaN only if none is known
        n_warned = getattr(self, n_attr)
        if not n_warned and not hottest >= warn:  # the usual tick
            return hottest, -1
        temps = arr.tolist()
        warned = getattr(self, warned_attr)
        if warned is None or len(warned) != len(temps):
            warned = [False] * len(temps)
            setattr(self, warned_attr, warned)
            n_warned = 0
        rearm = warn - TEMP_WARN_REARM_C
        names = obs.motor_names
        j_hot = -1
        for j, x in enumerate(temps):
            if x == hottest and j_hot < 0:
                j_hot = j
            if warned[j]:
                if x < rearm:
                    warned[j] = False
                    n_warned -= 1
            elif x >= warn:
                warned[j] = True
                n_warned += 1
                i = obs.arm_temp_idx[j]
                name = names[i] if i < len(names) else str(i)
                what = "" if part == "winding" else f"'s {part}"
                self._emit("warning", f"{name} ({i}){what} is at {x:.1f} °C, at or above the warning level {warn:g} °C: "
                           "kpid faults a motor before it overheats",
                           {"cause": cause, "motor": name, "index": i, "temperature_c": round(x, 2), "limit_c": warn},
                           self.contract_id)
        setattr(self, n_attr, n_warned)
        return hottest, j_hot

    def _overheat(self, obs: Observation) -> str | None:
        """The reason of a ``motor overheat`` (a watched winding or casing at its fault level; while in
        that fault, until :data:`TEMP_WARN_REARM_C` below it), else None."""
        p = self.p
        cool = TEMP_WARN_REARM_C if self.fault == Fault.MOTOR_OVERHEAT else 0.0
        for (x, j), lim, part, unitree in ((self._hot_winding, p.motor_temp_fault_c, "winding", 120),
                                           (self._hot_casing, p.casing_temp_fault_c, "casing", 85)):
            if x >= lim - cool:
                if j < 0:
                    j = int(np.nanargmax(obs.arm_temp_c if part == "winding" else obs.arm_casing_temp_c))
                i = obs.arm_temp_idx[j]
                name = obs.motor_names[i] if i < len(obs.motor_names) else str(i)
                key = "motor_temp_fault_c" if part == "winding" else "casing_temp_fault_c"
                if cool:
                    return (f"{name} ({i}) {part} at {x:.1f} °C has not cooled below {lim - cool:g} °C "
                            f"({TEMP_WARN_REARM_C:g} K under [safety] {key} = {lim:g} °C)")
                return (f"{name} ({i}) {part} at {x:.1f} °C, at or above [safety] {key} = {lim:g} °C "
                        f"(Unitree's own protection goes passive above {unitree} °C)")
        return None

    def trip(self, t: float, code: Fault, reason: str, source: str = "impedance", **detail) -> bool:
        """Enter ``fault`` (from any mode) with ``code`` and ``reason``: a ``fault`` event, then
        ``mode_changed``. Already in fault: one more ``fault`` event marked ``already_in_fault``.
        Returns True when the mode changed (the runtime damps and ends the contract)."""
        d = {"code": Fault(code).text, "source": source, **detail}
        if self.mode == Mode.FAULT:
            d["already_in_fault"] = True
            self._emit("fault", reason, d)
            return False
        cid = self.contract_id
        self.fault, self.fault_reason = Fault(code), reason
        self._end_contract()
        self._emit("fault", reason, d, cid)
        self._set_mode(Mode.FAULT, t, reason)
        return True

    def external_fault(self, t: float, code: Fault, reason: str, **detail) -> Action:
        """A fault found outside the tick (the supervisor: a loop process died or went silent). It
        stays a cause until :meth:`clear_external`."""
        still = f"the {detail.get('source', 'runtime')} still reports it ({reason})"
        self.external = (Fault(code), still)
        self.causes.setdefault(Fault(code), still)
        return Action.DAMP if self.trip(t, code, reason, **detail) else Action.NONE

    def clear_external(self) -> None:
        self.external = None
        self.causes.pop(Fault.PROCESS_DIED, None)
        self.causes.pop(Fault.PROCESS_SILENT, None)

    # -- contracts -----------------------------------------------------------------------------
    @property
    def accepts_contracts(self) -> bool:
        return self.mode in (Mode.HOLD, Mode.ACTIVE)

    def applied(self, t: float, info: ContractInfo, detail: dict | None = None) -> None:
        """A contract started running (the kernel applied it this tick): ``applied``, → ``active``."""
        self.contract = info
        self._clamp_since = None
        self._progress_last, self._progress_t, self._stall_reported = -1.0, t, False
        self._stream_stale = [False, False]
        self.stalls = 0
        self._emit("applied", "contract running", detail, info.contract_id)
        self._set_mode(Mode.ACTIVE, t, f"contract {info.contract_id} applied")

    def _to_hold(self, t: float, reason: str) -> Action:
        self._end_contract()
        self._set_mode(Mode.HOLD, t, reason)
        return Action.HOLD

    def _progress(self, t: float, obs: Observation) -> Action:
        c = self.contract
        cid = c.contract_id
        elapsed = obs.elapsed_s
        if c.duration_s is not None:
            done = elapsed >= c.duration_s
        elif c.open_ended:
            done = False
        else:
            done = obs.motion_done
        if done:
            self._emit("completed", "duration elapsed" if c.duration_s is not None else "motions ended",
                       {"elapsed_s": round(elapsed, 3), "progress": round(obs.progress, 4)}, cid)
            return self._to_hold(t, f"contract {cid} completed")
        if c.timeout_s is not None and elapsed > c.timeout_s:
            self._emit("stalled", f"timeout: not completed after {c.timeout_s:g} s",
                       {"elapsed_s": round(elapsed, 3), "progress": round(obs.progress, 4), "cause": "timeout"}, cid)
            return self._to_hold(t, f"contract {cid} timed out")
        p = obs.progress
        if p > self._progress_last + PROGRESS_EPS:
            self._progress_last, self._progress_t = p, t
            self._stall_reported = False
        elif not self._stall_reported and t - self._progress_t > self.p.stall_s and obs.lagging_hand is not None:
            self._stall_reported = True
            self.stalls += 1
            self._emit("stalled", "persistent tracking error: the hand lags its reference and progress has not "
                       f"moved for {self.p.stall_s:g} s", {"hand": obs.lagging_hand, "cause": "tracking", "progress": round(p, 4)},
                       cid)
        for i, h in enumerate(HANDS):
            if not c.streams[i]:
                continue
            stale = obs.stream_stale[i]
            if stale and not self._stream_stale[i]:
                self._emit("stalled", f"{h} reference stream stale: holding its last target",
                           {"hand": h, "cause": "stream_stale"}, cid)
            self._stream_stale[i] = stale
        return Action.NONE

    # -- mode commands -------------------------------------------------------------------------
    def command(self, cmd: str, t: float, why: str | None = None) -> tuple[bool, str | None, Action]:
        """A mode command (``enable``, ``hold``, ``stop``, ``reset``): (ok, reason or note, action).
        ``why`` is the reason given for the resulting ``mode_changed`` event."""
        m = self.mode
        if cmd == "enable":
            if m == Mode.IDLE:
                return self._enable(t, why or "enable")
            if m == Mode.FAULT:
                return False, "in fault: send reset first", Action.NONE
            return True, f"already enabled ({m.label})", Action.NONE
        if cmd == "hold":
            if m == Mode.ACTIVE:
                return True, None, self._to_hold(t, why or "hold command")
            if m == Mode.HOLD:
                return True, "already holding", Action.NONE
            return False, f"cannot hold from {m.label}: send {'reset' if m == Mode.FAULT else 'enable'} first", Action.NONE
        if cmd == "stop":
            if m == Mode.FAULT:
                return False, "in fault (arms already damped): send reset first", Action.NONE
            if m == Mode.IDLE:
                return True, "already idle", Action.NONE
            self._end_contract()
            self._set_mode(Mode.IDLE, t, why or "stop command")
            return True, None, Action.DAMP
        if cmd == "reset":
            if m != Mode.FAULT:
                return True, "nothing to reset: not in fault", Action.NONE
            cause = self.blocking_cause()
            if cause is not None:
                return False, f"the cause persists: {cause}", Action.NONE
            self.fault, self.fault_reason = None, ""
            return self._enable(t, why or "reset")
        return False, f"unknown command {cmd!r}", Action.NONE

    def _enable(self, t: float, why: str) -> tuple[bool, str | None, Action]:
        cause = self.blocking_cause()
        if cause is not None:
            return False, cause if Fault.STALE_STATE not in self.causes else "no fresh LowState", Action.NONE
        self._end_contract()
        self._set_mode(Mode.HOLD, t, why)
        return True, None, Action.ENABLE
