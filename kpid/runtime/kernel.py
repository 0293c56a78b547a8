"""The arm kernel in one object: the same step objects every runtime runs.

:class:`ArmKernel` owns, for both hands, the reference generators (motion cores), the arm
controller (KPI's impedance law, or a baseline), the wrench estimator and the adaptation
step, and exposes the three loop bodies:

- :meth:`control_tick` (500 Hz): kinematics, reference step, controller → the arm part of LowCmd;
- :meth:`estimator_tick` (200 Hz): palm wrench estimate from the drivers' torque estimates;
- :meth:`adaptation_tick` (100 Hz): directions resolved, θ updated toward the contract.

It does no I/O and reads no clock: time is passed in. The lockstep runtime calls the three
bodies in simulated time; the realtime daemon runs each in its own process.

Controllers (``controller=``):

- ``kpi``: impedance with the damping split, θ adapted online, bounded reference lead;
- ``kpi_fixed``: the same impedance with θ held at the contract's start values (adaptation
  off) and the reference advancing at the nominal rate, lead unbounded — the lead bound is
  part of KPI's reference conditioning;
- ``joint_pd``, ``mcc``: the baselines of :mod:`kpid.kernel.baselines` (IK + joint servo;
  MCC* admittance). They get the same nominal reference and ignore the contract's specs, except
  that MCC*'s admittance is given the contract's feedforward force (θ's feedforward, held at its
  start: a constrained feedforward spec's band target), as the paper's writing comparison does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import msgspec
import numpy as np
import pinocchio as pin

from kpid.config import Config
from kpid.kernel.adaptation import AdaptationOutput, AdaptationStep
from kpid.kernel.baselines import controller_names, make_arm_controller
from kpid.kernel.directions import DirectionContext, resolve
from kpid.kernel.estimator import WrenchEstimator
from kpid.kernel.impedance import ImpedanceStep, theta_default
from kpid.kernel.kinematics import Kinematics
from kpid.kernel.motion import HoldCore, min_jerk
from kpid.kernel.plan import ContractPlan, compile_contract, specs_from_contract
from kpid.kernel.safety import Fault
from kpid.kernel.reference import ReferenceGenerator, ReferenceOutput
from kpid.kernel.so3 import quat_wxyz_to_matrix
from kpid.kernel.types import HANDS, ArmCommand, HandMotionState, Theta
from kpid.motor_order import MOTOR_ACTUATOR_NAMES
from kpid.robot_model import RobotModel
from kpid.wire import Contract

CONTROLLERS: tuple[str, ...] = controller_names()  # the registry: kpid.kernel.baselines


@dataclass
class MotionSnapshot:
    """What the adaptation needs from the control side at 100 Hz (a fixed-size set of numbers,
    so the daemon can pass it between processes): per hand the motion quantities of
    :class:`~kpid.kernel.types.HandMotionState`, the path tangent and normal hint, the palm
    rotations, and the pelvis and torso rotations (frame -> kernel world)."""

    contract_id: str | None
    pelvis_rot: np.ndarray
    torso_rot: np.ndarray | None
    palm_rot: dict[str, np.ndarray]
    tangent: dict[str, np.ndarray | None]
    normal_hint: dict[str, np.ndarray | None]
    motion: dict[str, HandMotionState]
_UNBOUNDED_LEAD_M = 1.0e3


class ArmKernel:
    """Both arms' kernel (see the module docstring)."""

    def __init__(self, cfg: Config, rm: RobotModel, controller: str = "kpi"):
        if controller not in CONTROLLERS:
            from kpid.kernel.baselines.errors import UnknownControllerError

            raise UnknownControllerError(controller, CONTROLLERS)
        self.cfg, self.rm, self.controller = cfg, rm, controller
        self.kpi = controller in ("kpi", "kpi_fixed")
        motion = cfg.motion
        if controller != "kpi":
            motion = msgspec.structs.replace(motion, lead_max_m=_UNBOUNDED_LEAD_M)
        adapt = cfg.adaptation if controller == "kpi" else msgspec.structs.replace(cfg.adaptation, enabled=False)
        self.kin = Kinematics(rm)
        self.kin_est = Kinematics(rm)
        self.refgen = {h: ReferenceGenerator(motion) for h in HANDS}
        self.estimator = WrenchEstimator(cfg.estimator, joint_limits={
            h: (rm.q_lower_motor[rm.arm_motor_idx[h]], rm.q_upper_motor[rm.arm_motor_idx[h]]) for h in HANDS})
        self.adaptation = AdaptationStep(cfg.impedance, adapt)
        self.ctx = DirectionContext()
        if self.kpi:
            self.impedance = ImpedanceStep(rm, cfg.impedance)
            self.baseline = None
        else:
            self.impedance = None
            extra = {"efficiency": cfg.estimator} if controller == "mcc" else {}
            self.baseline = make_arm_controller(controller, rm, **extra)
        self.dt_control = 1.0 / cfg.rates.impedance_hz
        self.dt_estimator = 1.0 / cfg.rates.estimator_hz
        self.theta: dict[str, Theta] = {h: theta_default(cfg.impedance) for h in HANDS}
        self.rho = {h: 1.0 for h in HANDS}
        self.wrench = {h: np.zeros(6) for h in HANDS}
        #: the estimate's confidence per hand (kpid.kernel.estimator), and the threshold of trust
        self.wrench_confidence = {h: 1.0 for h in HANDS}
        self.min_confidence = float(cfg.estimator.min_confidence)
        self.plan: ContractPlan | None = None
        self.reference: dict[str, ReferenceOutput | None] = {h: None for h in HANDS}
        self.last_adaptation: AdaptationOutput | None = None
        self.last_commands: dict[str, ArmCommand] | None = None
        self.fault_reason = ""
        self.fault_code: Fault | None = None
        self._pending: Contract | ContractPlan | None = None
        #: contracts this kernel compiled itself (the lockstep; the daemon's impedance process is
        #: handed plans compiled in the gateway and keeps this at 0: tests check it)
        self.compiles = 0
        self._kin_key: tuple[int, int, int] | None = None  # (seq, tick, t_ns) of the state the kinematics are of
        self._theta_from: dict[str, Theta] | None = None
        self._theta_blend = {h: theta_default(cfg.impedance) for h in HANDS}
        self._t_applied: float | None = None
        self._torso_fid = rm.model.getFrameId("torso_link") if rm.model.existFrame("torso_link") else None
        self._tau_arm = {h: np.zeros(7) for h in HANDS}
        self._arm_idx = {h: np.asarray(rm.arm_motor_idx[h]) for h in HANDS}
        self.contract_id: str | None = None

    # -- contracts ---------------------------------------------------------------------------------

    def submit(self, contract: Contract | ContractPlan) -> None:
        """Queue a validated contract, or a plan compiled from one elsewhere (the daemon's gateway,
        :mod:`kpid.kernel.plan_codec`); it is applied at the start of the next control tick."""
        self._pending = contract

    def drop_pending(self) -> None:
        """Forget a contract queued by :meth:`submit` that has not been applied yet."""
        self._pending = None

    @property
    def pending(self) -> Contract | ContractPlan | None:
        """The contract (or plan) queued by :meth:`submit` and not yet applied (or None)."""
        return self._pending

    def follow_specs(self, contract: Contract | None) -> None:
        """For a runtime that only adapts (the daemon's adaptation process): adapt to ``contract``'s
        specs, whose motion another process runs (None: no contract)."""
        if contract is None:
            self.plan = None
            self.adaptation.start([])
            return
        specs = specs_from_contract(contract)
        self.plan = ContractPlan(contract.id, {}, {}, specs, contract.duration_s, contract.timeout_s)
        self.adaptation.start(specs)

    def set_theta(self, hand: str, stiffness: np.ndarray, damping: np.ndarray, rho: float, feedforward: np.ndarray) -> None:
        """θ computed elsewhere (the daemon's adaptation process) for the running contract: used
        from the next control tick (copied). A non-finite ρ leaves the reference rate as it is."""
        self.theta[hand] = Theta(np.array(stiffness, dtype=float).reshape(6, 6), np.array(damping, dtype=float).reshape(6, 6),
                                 float(rho), np.array(feedforward, dtype=float))
        if math.isfinite(rho):
            self.rho[hand] = float(rho)

    def restart_at_measured(self, t: float) -> None:
        """Drop every reference: the next control tick starts a hold at the measured palm poses
        (enable, reset). θ goes to its defaults."""
        for h in HANDS:
            self.refgen[h] = ReferenceGenerator(self.refgen[h].params)
            self.reference[h] = None
        self._pending = None
        self.hold_here(t)

    def push_stream(self, hand: str, t: float, frame: str, pos, quat_wxyz, *, now: float | None = None,
                    seq: int | None = None) -> str:
        """A streamed palm target for ``hand`` sampled at kernel time ``t`` [s] and received at
        ``now`` (default ``t``), in ``frame`` (``pelvis``, ``torso`` or ``world``; pelvis where the
        frame is not available), with sequence number ``seq`` (None: not checked). Returns
        ``"accepted"``, the reason the stream core dropped it (``"out_of_order"``, ``"stale"``,
        ``"future"``), or ``"not_stream"`` when the hand's motion is not a stream (ignored)."""
        core = self.refgen[hand].core
        if core is None or not core.is_stream:
            return "not_stream"
        frames = self.frames()
        R, p = frames.get(frame, frames["pelvis"])
        return core.push(t, R @ np.asarray(pos, dtype=float) + p, R @ quat_wxyz_to_matrix(quat_wxyz), now=now, seq=seq)

    def stream_counts(self, hand: str) -> dict[str, int] | None:
        """The hand's stream core counters (accepted, dropped per reason, step-limited), or None."""
        core = self.refgen[hand].core
        if core is None or not core.is_stream:
            return None
        return {"accepted": core.n_pushed, **core.n_dropped, "limited": core.n_limited}

    def is_stream(self, hand: str) -> bool:
        """The hand's motion is a stream (targets pushed by :meth:`push_stream`)."""
        core = self.refgen[hand].core
        return core is not None and core.is_stream

    def _torso_pose(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(R, p) of the torso in the kernel world from the last kinematics pass (None without a torso)."""
        if self._torso_fid is None:
            return None
        oMf = pin.updateFramePlacement(self.kin.model, self.kin.data, self._torso_fid)
        return oMf.rotation.copy(), oMf.translation.copy()

    def frames(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """The frames a contract may name, as (R, p) into the kernel world, from the last kinematics pass."""
        R_pelvis = quat_wxyz_to_matrix(self.kin.base_quat_wxyz)
        frames = {"world": (np.eye(3), np.zeros(3)), "pelvis": (R_pelvis, np.zeros(3))}
        torso = self._torso_pose()
        if torso is not None:
            frames["torso"] = torso
        return frames

    def start_poses(self, kin=None) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Per hand (pos, rot) a contract's motion starts from: the current conditioned reference
        where there is one (no jump), else the measured palm (``kin``, default the last pass)."""
        kin = self.kin.palms if kin is None else kin
        palms = {}
        for h in HANDS:
            ref = self.reference[h]
            if ref is not None:
                palms[h] = (ref.target.pos.copy(), ref.target.rot.copy())
            else:
                palms[h] = (kin[h].pos.copy(), kin[h].rot.copy())
        return palms

    def _apply(self, pending: Contract | ContractPlan, t: float, kin) -> None:
        if isinstance(pending, ContractPlan):
            # compiled off the loop (the daemon's gateway, issue 15 §1) from the pose the control side
            # last published: the refgen's replace() blends the few-mm offset between that pose and the
            # current reference out over motion.ramp_s (none while holding: the reference stood still);
            # a stream's clock starts now. Cost: O(1) per hand, no compile.
            plan = pending
            for h in HANDS:
                core = plan.cores[h]
                if core.is_stream and core.t0 != t:
                    core.restart_at(t)
        else:
            # the lockstep (no deadlines) compiles in the tick, from exactly the current reference
            self.compiles += 1
            plan = compile_contract(pending, self.start_poses(kin), self.frames(), t)
        for h in HANDS:
            gen = self.refgen[h]
            if gen.started:
                gen.replace(plan.cores[h], t)
            else:
                gen.start(plan.cores[h], t)
        self.adaptation.start(plan.specs)
        self._theta_from = {h: self._theta_used(h, t).copy() for h in HANDS}
        self.plan = plan
        self.contract_id = plan.contract_id
        self._t_applied = t
        self.rho = {h: 1.0 for h in HANDS}
        self._render_theta()

    def _render_theta(self) -> None:
        if self.plan is None or not self.plan.specs:  # nothing to render: spare the apply tick the snapshot
            return
        resolved = self._resolve(self.motion_snapshot())
        if resolved is None:
            return
        theta = self.adaptation.render(resolved)
        for h in HANDS:
            if h in theta:
                self.theta[h] = theta[h]

    def _theta_used(self, h: str, t: float) -> Theta:
        """θ the impedance law uses at t: after a contract change, the old θ blends into the new
        over ``motion.ramp_s`` (min-jerk weight; a convex blend of PSD matrices stays PSD), so a
        replacement never steps the commanded torque."""
        if self._theta_from is None or self._t_applied is None:
            return self.theta[h]
        u = (t - self._t_applied) / self.cfg.motion.ramp_s
        if u >= 1.0:
            self._theta_from = None
            return self.theta[h]
        w = min_jerk(max(u, 0.0))[0]
        a, b = self._theta_from[h], self.theta[h]
        blend = self._theta_blend[h]
        np.multiply(a.stiffness, 1.0 - w, out=blend.stiffness)
        blend.stiffness += w * b.stiffness
        np.multiply(a.damping, 1.0 - w, out=blend.damping)
        blend.damping += w * b.damping
        np.multiply(a.feedforward, 1.0 - w, out=blend.feedforward)
        blend.feedforward += w * b.feedforward
        blend.rho = b.rho
        return blend

    @property
    def t_applied(self) -> float | None:
        return self._t_applied

    def hold_here(self, t: float) -> None:
        """Replace whatever runs by a hold at the current reference, default θ (mode hold)."""
        self._theta_from = {h: self._theta_used(h, t).copy() for h in HANDS}
        self._t_applied = t
        self.plan = None
        self.contract_id = None
        self.adaptation.start([])
        for h in HANDS:
            ref = self.reference[h]
            if ref is None:
                continue
            self.refgen[h].replace(HoldCore(ref.target.pos.copy(), ref.target.rot.copy()), t)
        self.theta = {h: theta_default(self.cfg.impedance) for h in HANDS}
        self.rho = {h: 1.0 for h in HANDS}

    def begin_calibration(self) -> None:
        """Free-space bias calibration of the wrench estimate(s): KPI's estimator, and MCC*'s own."""
        self.estimator.begin_calibration()
        if self.controller == "mcc":
            self.baseline.estimator.begin_calibration(self.cfg.estimator.bias_samples * int(
                round(self.cfg.rates.impedance_hz / self.cfg.rates.estimator_hz)))

    # -- loops -------------------------------------------------------------------------------------

    def control_tick(self, state, t: float, out_cmd) -> bool:
        """One 500 Hz tick from a LowState at kernel time ``t`` [s]; fills the arm motors of
        ``out_cmd`` (a LowCmd). Returns False (and writes a damping command) on a fault."""
        kin = self.kin.update(state.q, state.dq, state.imu_quat_wxyz)
        self._kin_key = (state.seq, state.tick, state.t_ns) if self.kin.valid else None
        if not self.kin.valid:
            self._damp(out_cmd, "non-finite robot state", Fault.NON_FINITE_STATE)
            return False
        for h in HANDS:
            if not self.refgen[h].started:
                self.refgen[h].start(HoldCore(kin[h].pos.copy(), kin[h].rot.copy()), t)
        if self._pending is not None:
            contract, self._pending = self._pending, None
            self._apply(contract, t, kin)
        target = {}
        for h in HANDS:
            rho = self.rho[h] if self.controller == "kpi" else 1.0
            ref = self.refgen[h].step(t, rho, kin[h].pos)
            self.reference[h] = ref
            target[h] = ref.target
        if self.kpi:
            theta = self.theta if self._theta_from is None else {h: self._theta_used(h, t) for h in HANDS}
            out = self.impedance.step(kin, target, theta)
            if out.fault:
                self._damp(out_cmd, out.fault_reason, Fault.KERNEL)
                return False
            cmds = out.command
        elif self.controller == "mcc":
            for h in HANDS:
                state.tau_est.take(self._arm_idx[h], out=self._tau_arm[h])
            # the contract's feedforward force (a constrained feedforward spec's band target; 0 otherwise)
            ff = {h: self.theta[h].feedforward for h in HANDS}
            cmds = self.baseline.step(kin, target, None, self.dt_control, tau_est=self._tau_arm, feedforward=ff)
        else:
            cmds = self.baseline.step(kin, target, None, self.dt_control)
        for h in HANDS:
            c, idx = cmds[h], self._arm_idx[h]
            out_cmd.mode[idx] = 1
            out_cmd.q[idx] = c.q
            out_cmd.dq[idx] = c.dq
            out_cmd.kp[idx] = c.kp
            out_cmd.kd[idx] = c.kd
            out_cmd.tau[idx] = c.tau
        if not (np.all(np.isfinite(out_cmd.tau)) and np.all(np.isfinite(out_cmd.q))):
            self._damp(out_cmd, "non-finite command", Fault.NON_FINITE_COMMAND)
            return False
        self.last_commands = cmds
        return True

    def _damp(self, out_cmd, reason: str, code: Fault) -> None:
        kd = self.cfg.safety.damping_kd_nms_rad
        for h in HANDS:
            idx = self._arm_idx[h]
            out_cmd.mode[idx] = 1
            out_cmd.kp[idx] = 0.0
            out_cmd.dq[idx] = 0.0
            out_cmd.kd[idx] = kd
            out_cmd.tau[idx] = 0.0
            out_cmd.q[idx] = np.nan_to_num(out_cmd.q[idx])  # unused at kp 0, but never NaN on the wire
        self.fault_reason = reason
        self.fault_code = code

    def estimator_tick(self, state, t: float) -> dict[str, np.ndarray]:  # noqa: ARG002 - time kept for symmetry
        """One 200 Hz tick: the palm wrench estimate (robot-on-environment, world) per hand."""
        if self._kin_key is not None and (state.seq, state.tick, state.t_ns) == self._kin_key:
            kin = self.kin.palms  # the control tick computed these from this very state
        else:
            kin = self.kin_est.update(state.q, state.dq, state.imu_quat_wxyz)
        for h in HANDS:
            state.tau_est.take(self._arm_idx[h], out=self._tau_arm[h])
        out = self.estimator.step(kin, self._tau_arm, self.dt_estimator)
        for h in HANDS:
            self.wrench[h][:] = out.wrench[h]
            self.wrench_confidence[h] = out.confidence[h]
        return self.wrench

    def limit_joints(self, hand: str) -> tuple[str, ...]:
        """The arm joints of ``hand`` the impedance law's limit guard acts on now (names)."""
        if self.impedance is None:
            return ()
        act = self.impedance.out.limit_active[hand]
        if not act.any():
            return ()
        return tuple(MOTOR_ACTUATOR_NAMES[int(self._arm_idx[hand][i])] for i in np.flatnonzero(act))

    def motion_snapshot(self) -> MotionSnapshot:
        """The 100 Hz half that needs the reference generators (the control side): each hand's
        motion quantities, tangents and frame rotations, from the latest control tick."""
        kin = self.kin.palms
        h_s = self.cfg.adaptation.horizon_s
        torso = self._torso_pose()
        snap = MotionSnapshot(
            contract_id=self.contract_id,
            pelvis_rot=quat_wxyz_to_matrix(self.kin.base_quat_wxyz),
            torso_rot=None if torso is None else torso[0],
            palm_rot={h: kin[h].rot.copy() for h in HANDS},
            tangent={},
            normal_hint={},
            motion={},
        )
        for h in HANDS:
            gen = self.refgen[h]
            if not gen.started:
                return snap
            snap.tangent[h] = gen.tangent()
            snap.normal_hint[h] = gen.normal_hint()
            m = snap.motion[h] = gen.hand_motion_state(kin[h].pos, kin[h].rot, kin[h].twist, self.wrench[h],
                                                       self.rho[h], h_s)
            m.wrench_confidence = c = float(self.wrench_confidence[h])
            m.wrench_trusted = c >= self.min_confidence
            m.limit_joints = self.limit_joints(h)
        return snap

    def _resolve(self, snap: MotionSnapshot) -> list | None:
        if self.plan is None or not self.plan.specs:
            return None
        self.ctx.set_frames(pelvis=snap.pelvis_rot, left_palm=snap.palm_rot["left"], right_palm=snap.palm_rot["right"])
        if snap.torso_rot is not None:
            self.ctx.set_frame("torso", snap.torso_rot)
        for h in HANDS:
            self.ctx.set_motion(h, snap.tangent.get(h), snap.normal_hint.get(h))
        return [resolve(s, self.ctx) for s in self.plan.specs]

    def adapt(self, snap: MotionSnapshot, wrench: dict[str, np.ndarray] | None = None) -> AdaptationOutput | None:
        """The 100 Hz half that solves (the adaptation side): directions resolved from the
        snapshot, θ and ρ updated. ``wrench`` overrides the snapshot's wrench estimate."""
        resolved = self._resolve(snap)
        if resolved is None or len(snap.motion) != len(HANDS):
            return None
        motion = snap.motion
        if wrench is not None:
            for h in HANDS:
                motion[h].wrench_est = wrench[h]
        out = self.adaptation.step(resolved, motion)
        self.last_adaptation = out
        for h in HANDS:
            if h in out.theta:
                self.theta[h] = out.theta[h]
            if h in out.rho and math.isfinite(out.rho[h]):
                self.rho[h] = float(out.rho[h])
        return out

    def adaptation_tick(self, t: float) -> AdaptationOutput | None:  # noqa: ARG002
        """One 100 Hz tick in one process: :meth:`motion_snapshot` then :meth:`adapt`."""
        if self.plan is None or not self.plan.specs:
            return None
        return self.adapt(self.motion_snapshot())

    # -- progress ----------------------------------------------------------------------------------

    def motion_done(self) -> bool:
        """True when every moving hand's motion core has reached its end."""
        if self.plan is None:
            return False
        return all(self.reference[h] is not None and self.reference[h].done for h in HANDS if self.plan.moving[h])

    def progress(self) -> float:
        """Fraction of the contract's motion done (the slowest moving hand)."""
        if self.plan is None:
            return 0.0
        vals = [self.reference[h].progress for h in HANDS if self.plan.moving[h] and self.reference[h] is not None]
        return min(vals) if vals else 0.0
