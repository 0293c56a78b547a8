"""The arm kernel under the mode-and-safety machine: what one control tick does, in every runtime.

:class:`GuardedKernel` joins :class:`~kpid.runtime.kernel.ArmKernel` (the controllers, the
estimator, the adaptation) and :class:`~kpid.kernel.safety.SafetyMachine` (modes, faults,
contract progress). The daemon's impedance process and the lockstep simulator both call
:meth:`GuardedKernel.tick` once per control period, so a trial in the simulator runs under the
limits and the mode rules the robot runs under; only the I/O around it differs (shared memory
and Zenoh there, the simulated link here).

Per tick: in ``hold``/``active`` with a fresh state, the kernel's control tick fills the arm
motors of the LowCmd; any exception in it takes the damping path (a contract that cannot be
compiled from the current pose is rejected first and the tick retried without it: the lockstep
compiles in the tick; the daemon hands over plans the gateway compiled, so its tick never does). Then the
machine judges the tick (:class:`~kpid.kernel.safety.Observation`): a fault, or the contract's
completion, timeout or stall. In ``idle``/``fault`` the arms get the damping command (kp 0,
dq* 0, kd = ``safety.damping_kd_nms_rad``, tau 0) and the machine only records which causes
are still present (a reset is refused while one is).

Events go to :attr:`GuardedKernel.events` as :class:`PendingEvent`; the runtime stamps
``damping_ns`` on fault events once it has actually written the damping command
(:meth:`GuardedKernel.drain`) and publishes or records them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from kpid.errors import KpidError
from kpid.kernel.safety import Action, ContractInfo, Fault, GATE_CLOSED, Mode, Observation, SafetyMachine
from kpid.kernel.types import HANDS
from kpid.motor_order import MOTOR_ACTUATOR_NAMES
from kpid.runtime.kernel import ArmKernel


@dataclass
class PendingEvent:
    """An event as a runtime publishes it (``kpid.wire.Event`` fields)."""

    kind: str
    t_ns: int
    contract_id: str | None = None
    reason: str = ""
    detail: dict = field(default_factory=dict)
    errors: list = field(default_factory=list)


def contract_id_of(contract) -> str:
    """The id of a wire Contract or of a ContractPlan compiled from one."""
    cid = getattr(contract, "contract_id", None)
    return cid if cid is not None else contract.id


class GuardedKernel:
    """ArmKernel + SafetyMachine (see the module docstring).

    ``epoch_ns``: the runtime clock's value at kernel time 0 (the daemon's epoch; 0 in the
    lockstep, whose clock is simulated time). ``mode``/``fault_reason``: where the machine
    starts (a restarted impedance process inherits a fault)."""

    def __init__(self, cfg, rm, controller: str = "kpi", *, epoch_ns: int = 0, mode: Mode = Mode.IDLE,
                 fault_reason: str = ""):
        self.cfg = cfg
        self.kernel = ArmKernel(cfg, rm, controller)
        # the robot's variant is checked on the real G1 (the simulator always reports the 29-DoF G1's 5)
        on_g1 = getattr(cfg, "backend", "mujoco") == "g1"
        model = getattr(cfg, "model", None)
        self.machine = SafetyMachine(
            cfg.safety, mode, fault_reason,
            mode_machines=tuple(model.mode_machines) if on_g1 and model is not None else None,
            model_name=(f"the model {model.path}" if model is not None and model.path else
                        "kpid's own G1 model (g1_29dof_rev_1_0)"))
        if mode == Mode.FAULT:
            self.machine.fault = Fault.KERNEL
        self.epoch_ns = int(epoch_ns)
        self.arm_idx = np.concatenate([np.asarray(rm.arm_motor_idx[h]) for h in HANDS])
        self.obs = Observation(MOTOR_ACTUATOR_NAMES, tuple(self.arm_idx.tolist()))
        self._dq_arm = np.zeros(self.arm_idx.size)
        self.kd_damp = cfg.safety.damping_kd_nms_rad
        self.stale_s = cfg.safety.stale_state_s
        self.events: list[PendingEvent] = []
        #: (seq, accepted_ns, contract) submitted and not yet applied
        self.pending: tuple[int, int, object] | None = None
        #: sequence number of the running contract (0: none)
        self.applied_seq = 0
        #: the wrench estimate's bias is calibrated (set by the runtime: the wrench limit applies then)
        self.wrench_calibrated = False
        #: the command of the last tick was the damping command
        self.damping = True

    # -- state ---------------------------------------------------------------------------------
    @property
    def mode(self) -> Mode:
        return self.machine.mode

    @property
    def fault_reason(self) -> str:
        return self.machine.fault_reason

    @property
    def contract_id(self) -> str | None:
        return self.machine.contract_id

    def t_of(self, now_ns: int) -> float:
        """Kernel time [s] of a runtime clock reading [ns]."""
        return (now_ns - self.epoch_ns) * 1e-9

    # -- events --------------------------------------------------------------------------------
    def _collect(self, now_ns: int) -> None:
        for kind, cid, reason, detail in self.machine.drain():
            if kind == "fault":
                detail.setdefault("noticed_ns", now_ns)
            self.events.append(PendingEvent(kind, now_ns, cid, reason, detail))

    def emit(self, kind: str, now_ns: int, contract_id: str | None = None, reason: str = "", detail: dict | None = None,
             errors=None) -> None:
        self.events.append(PendingEvent(kind, now_ns, contract_id, reason, detail or {}, list(errors or [])))

    def drain(self, damping_ns: int | None = None) -> list[PendingEvent]:
        """The events since the last drain. ``damping_ns``: when the runtime wrote this tick's
        damping command; stamped (with the latency from ``noticed_ns``) on the fault events."""
        out, self.events = self.events, []
        if damping_ns is not None:
            for e in out:
                if e.kind == "fault" and "damping_ns" not in e.detail:
                    e.detail["damping_ns"] = int(damping_ns)
                    e.detail["latency_s"] = round((damping_ns - e.detail.get("noticed_ns", damping_ns)) * 1e-9, 6)
        return out

    # -- inputs --------------------------------------------------------------------------------
    def submit(self, contract, now_ns: int, seq: int = 0, accepted_ns: int = 0) -> bool:
        """Queue a validated contract (or a :class:`~kpid.kernel.plan.ContractPlan` compiled from one
        off the loop) for the next tick; refused (a ``rejected`` event) unless the mode is ``hold``
        or ``active``."""
        if not self.machine.accepts_contracts:
            self.emit("rejected", now_ns, contract_id_of(contract), f"not applied: daemon is in {self.mode.label}",
                      {"seq": seq})
            return False
        self.kernel.submit(contract)
        self.pending = (seq, accepted_ns, contract)
        return True

    def command(self, cmd: str, now_ns: int, why: str | None = None) -> tuple[bool, str | None]:
        """A mode command (enable, hold, stop, reset): (ok, reason)."""
        t = self.t_of(now_ns)
        ok, reason, act = self.machine.command(cmd, t, why)
        self._act(act, t)
        self._collect(now_ns)
        return ok, reason

    def external_fault(self, now_ns: int, code: Fault, reason: str, **detail) -> None:
        """A fault found outside the tick (a loop process died or went silent); a cause until
        :meth:`clear_external`. The runtime writes the damping command next."""
        act = self.machine.external_fault(self.t_of(now_ns), code, reason, **detail)
        self._act(act, self.t_of(now_ns))
        self._collect(now_ns)

    def clear_external(self) -> None:
        self.machine.clear_external()

    # -- the tick ------------------------------------------------------------------------------
    def tick(self, state, now_ns: int, state_age_ns: int | None, out_cmd) -> bool:
        """One control tick. ``state``: the newest LowState (None before the first), ``state_age_ns``
        its age on the runtime's clock. Fills the arm motors of ``out_cmd``; True when that is the
        controller's command, False when it is the damping command."""
        k, m, obs = self.kernel, self.machine, self.obs
        t = self.t_of(now_ns)
        obs.state_age_s = math.inf if state is None or state_age_ns is None else state_age_ns * 1e-9
        obs.tick_fault = None
        obs.clamped = False
        controlled = False
        if state is not None:
            if m.mode in (Mode.HOLD, Mode.ACTIVE) and obs.state_age_s <= self.stale_s:
                controlled = self._control(state, t, now_ns, out_cmd)
            else:
                k.kin.update(state.q, state.dq, state.imu_quat_wxyz)
            self._observe(state, t, controlled)
        act = m.step(t, obs)
        self._act(act, t)
        self._collect(now_ns)
        if controlled and act != Action.DAMP and m.mode in (Mode.HOLD, Mode.ACTIVE):
            self.damping = False
            return True
        self.damp(out_cmd, state)
        return False

    def _control(self, state, t: float, now_ns: int, out_cmd) -> bool:
        k, obs = self.kernel, self.obs
        try:
            try:
                ok = k.control_tick(state, t, out_cmd)
            except KpidError as exc:
                if self.pending is None:
                    raise
                # the pending contract cannot run from here (e.g. a circle whose axis passes
                # through the hand): compile_contract raised before touching the running motion
                seq, _acc, c = self.pending
                self.pending = None
                from kpid.wire import FieldError

                self.emit("rejected", now_ns, contract_id_of(c), f"cannot run from the current pose: {exc}", {"seq": seq},
                          [FieldError(path=getattr(exc, "path", "$") or "$", reason=getattr(exc, "reason", str(exc)))])
                ok = k.control_tick(state, t, out_cmd)
        except Exception as exc:  # noqa: BLE001 - a kernel bug: damp now rather than die
            obs.tick_fault, obs.tick_reason = Fault.KERNEL, f"kernel error: {type(exc).__name__}: {exc}"
            return False
        if not ok:
            obs.tick_fault, obs.tick_reason = k.fault_code or Fault.KERNEL, k.fault_reason
            return False
        if self.pending is not None and k.pending is None:
            seq, acc_ns, c = self.pending
            self.pending = None
            plan = k.plan
            self.applied_seq = seq
            info = ContractInfo(plan.contract_id, plan.duration_s, plan.timeout_s, plan.open_ended,
                                tuple(k.is_stream(h) and plan.moving[h] for h in HANDS))
            self.machine.applied(t, info, {"seq": seq, "accepted_ns": acc_ns, "applied_ns": now_ns,
                                           "latency_s": round((now_ns - acc_ns) * 1e-9, 6) if acc_ns else None})
        return True

    def _observe(self, state, t: float, controlled: bool) -> None:
        k, obs = self.kernel, self.obs
        kin = k.kin
        obs.state_finite = kin.valid
        for i, h in enumerate(HANDS):
            v = kin.palms[h].twist
            obs.palm_speed_m_s[i] = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
            f = k.wrench[h]
            obs.wrench_n[i] = math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2])
        dq = state.dq.take(self.arm_idx, out=self._dq_arm)
        obs.joint_speed_rad_s = max(float(dq.max()), -float(dq.min()))
        obs.motor_fault = state.motor_fault
        obs.motor_status_bits = state.motor_status_bits
        state.temperature_c.take(self.arm_idx, out=obs.arm_temp_c)
        state.casing_temperature_c.take(self.arm_idx, out=obs.arm_casing_temp_c)
        obs.mode_machine = state.mode_machine
        obs.wrench_calibrated = self.wrench_calibrated
        if controlled:
            cmds = k.last_commands
            obs.clamped = cmds is not None and bool(cmds["left"].clamped.any() or cmds["right"].clamped.any())
            if obs.clamped:
                for h in HANDS:
                    c = cmds[h].clamped
                    if c.any():
                        obs.clamped_motor = MOTOR_ACTUATOR_NAMES[int(k._arm_idx[h][int(np.argmax(c))])]  # noqa: SLF001
                        break
        plan = k.plan
        if self.machine.mode == Mode.ACTIVE and plan is not None:
            obs.elapsed_s = t - (k.t_applied if k.t_applied is not None else t)
            obs.motion_done = k.motion_done()
            obs.progress = k.progress()
            lag = None
            for i, h in enumerate(HANDS):
                ref = k.reference[h]
                stream = k.is_stream(h)
                obs.stream_stale[i] = bool(stream and ref is not None and ref.stale)
                # held back: the conditioned phase barely advances (the lead bound closed, or ρ near 0)
                if (lag is None and plan.moving[h] and ref is not None and not ref.done and ref.rate < GATE_CLOSED
                        and not stream):
                    lag = h
            obs.lagging_hand = lag

    def _act(self, act: Action, t: float) -> None:
        k = self.kernel
        if act == Action.NONE:
            return
        self.applied_seq = 0
        self.pending = None
        k.drop_pending()
        if act == Action.ENABLE:
            k.restart_at_measured(t)
        else:  # HOLD, DAMP: end the contract, hold at the current reference (kept while damped)
            k.hold_here(t)

    def damp(self, out_cmd, state=None) -> None:
        """The damping command on the arm motors of ``out_cmd`` (q* = the measured position)."""
        idx = self.arm_idx
        out_cmd.mode[idx] = 1
        out_cmd.kp[idx] = 0.0
        out_cmd.dq[idx] = 0.0
        out_cmd.kd[idx] = self.kd_damp
        out_cmd.tau[idx] = 0.0
        src = state.q if state is not None else out_cmd.q
        out_cmd.q[idx] = np.nan_to_num(src[idx])
        self.damping = True
