"""The 500 Hz Cartesian impedance step with the damping split (paper Sec. III-B, eq. imp and
eq. damping-split).

Law, per palm, world frame (see :mod:`kpid.kernel.kinematics`)::

    τ = Jᵀ (K e − Kd v + F_ff) + τ_g + τ_null
    e = [clip(p_ref − p), clip(log(R_ref Rᵀ))]          (6,)  [m, rad]
    v = J q̇                                             arm-induced palm twist
    τ_null = N (Kq (q0 − q) − Dq q̇),  N = I − Jᵀ (J Jᵀ + λ² I)⁻¹ J

``K`` = θ.stiffness, ``Kd`` = θ.damping, ``F_ff`` = θ.feedforward (robot-on-environment
wrench: in static contact the palm pushes the environment with K e + F_ff), ``τ_g`` the
arm's gravity torque from the measured base attitude, ``Kq``/``Dq`` the scalar posture
gains and ``q0`` the posture of :class:`ImpedanceParams`. ``λ`` = ``nullspace_pinv_damping``.
The position error is clipped to ``max_pose_error_m`` in norm and the rotation error to
``max_rot_error_rad``, so a far reference cannot command a huge force. θ.rho is not read
here: the reference it conditions arrives already conditioned as the PalmTarget. The law
is the paper's (damping acts on the palm velocity, not on its difference to the
reference velocity); ``reference_twist_damping = true`` adds ``Jᵀ Kd v_ref`` (PalmTarget.twist)
as a host feed-forward for smoother tracking of fast references (off by default, as the
adaptation's force prediction assumes the paper's law).

**Damping split** (``damping_mode = "split"``). All joint-space damping of the law,

    D = Jᵀ Kd J + Dq N        (7,7), symmetric,

is split into its diagonal and off-diagonal parts. The diagonal goes to the motor
drivers' damping gains, which the drivers close at their own rate on fresh velocity
(``kp = 0``, ``q = q_meas``, ``dq = 0``, ``kd = D_ii``; a negative ``D_ii``, possible only for
an indefinite Kd, is kept on the host instead); the host sends

    tau = Jᵀ (K e + F_ff) + τ_g + N Kq (q0 − q) − D_off q̇

so that in the zero-delay limit (the driver applying ``kd (0 − q̇)`` with the same q̇)
the total motor torque equals the full law. The null-space damping ``Dq N`` therefore
goes through the same split as the Cartesian damping (its diagonal to the drivers).

**Host mode** (``damping_mode = "host"``, for the delay experiment): ``kd = 0`` and the host
torque carries the whole law including ``−D q̇``.

**Joint-limit guard.** Within ``limit_margin_rad`` of a position limit, the part of the law's
torque that drives the joint further toward the limit (``Jᵀ (K e + F_ff)`` and the posture term;
not gravity, not damping) is scaled by s = d / margin (d the distance to the limit: 1 at the
margin, 0 on the limit), and a torque away from the limit, ``limit_torque_fraction`` of the
joint's torque limit times (1 − s), is added. The arm therefore does not press its own hard
stops: the stop's reaction, which no actuator reports and which made the wrench estimate and a
contract's force band meaningless (a wrist driven past its limit pried a grasp open at 87–114 N
against a 25 N cap), is not there; what the law wanted and the guard withheld is reported
(``limit_active`` per joint) so the adaptation can say a band is out of reach because of a
limit. Needs the model's limits (``rm.q_lower_motor``/``q_upper_motor``); margin 0 turns it off.

**Torque limits** sit below the law: per motor, ``limit = torque_limit_scale ·
rm.torque_limit_motor``; the host ``tau`` is clamped so that the torque the driver is expected
to apply, ``tau + kd (0 − q̇)``, stays within ``±limit``. ``tau_requested`` (before) and
``tau`` (after) are both reported, ``clamped`` marks the motors that hit the bound.

**Faults.** A non-finite value anywhere in the inputs (kinematics, targets, θ), a missing
hand, or a non-finite result puts *both* arms into the safe damping command: ``kp = 0``,
``kd = fault_kd_nms_rad``, ``dq = 0``, ``q = q_meas`` (0 where not finite), ``tau = τ_g`` where the
arm's gravity is finite, else 0. ``ImpedanceOutput.fault`` is set with a reason. Never NaN out.

**Buffers.** :class:`ImpedanceStep` owns its output and reuses it: every array in the returned
:class:`ImpedanceOutput` is overwritten by the next ``step``; call ``.copy()`` to keep one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from operator import sub

import numpy as np

from kpid.kernel.damping import critical_damping
from kpid.kernel.so3 import rotation_error
from kpid.kernel.types import HANDS, N_ARM, ArmCommand, PalmKinematics, PalmTarget, Theta
from kpid.kernel.impedance_params import (  # noqa: F401 - defined apart (no numpy for kpid.config), re-exported
    DEFAULT_POSTURE_LEFT_RAD,
    DEFAULT_POSTURE_RIGHT_RAD,
    ArmPosture,
    Float7,
    ImpedanceParams,
    _bounds,
    _inside,
)

try:  # the gufunc behind np.linalg.solve, without its Python wrapper (~3 µs less per call)
    from numpy.linalg import _umath_linalg as _ul

    _solve = _ul.solve
    _solve(np.eye(2), np.ones((2, 1)))
except Exception:  # pragma: no cover - other numpy layouts
    _solve = np.linalg.solve

__all__ = [
    "ArmPosture",
    "ImpedanceParams",
    "ImpedanceOutput",
    "ImpedanceStep",
    "theta_default",
    "DEFAULT_POSTURE_LEFT_RAD",
    "DEFAULT_POSTURE_RIGHT_RAD",
]

def theta_default(params: ImpedanceParams) -> Theta:
    """θ at the defaults: diagonal stiffness (kp_trans ×3, kp_rot ×3), critical damping, ρ = 1, F_ff = 0."""
    K = np.diag([params.kp_trans_n_m] * 3 + [params.kp_rot_nm_rad] * 3)
    return Theta(stiffness=K, damping=critical_damping(K, params), rho=1.0, feedforward=np.zeros(6))


@dataclass
class ImpedanceOutput:
    """What one impedance step produced (arrays reused by the step; see the module docstring).

    Per hand:
    - ``command``: the driver command (ArmCommand, 7 motors).
    - ``pose_error``: e (6,) [m, rad] after clipping; ``error_clipped`` whether it was clipped.
    - ``wrench_cmd``: the law's Cartesian wrench K e − Kd v + F_ff (+ Kd v_ref if enabled) (6,) [N, N·m],
      robot-on-environment, world frame (the full law, whatever the damping mode).
    - ``joint_damping``: D = Jᵀ Kd J + Dq N (7,7) [N·m·s/rad].
    - ``tau_total``: the torque the driver is expected to apply, tau + kd (0 − q̇), after the clamp.
    - ``limit_active``: (7,) bool, the joints the limit guard acted on (within the margin, the law
      driving them toward the limit).
    ``fault`` with ``fault_reason`` when the safe damping command was sent; ``clamped`` if any motor
    was torque-clamped.
    """

    command: dict[str, ArmCommand]
    pose_error: dict[str, np.ndarray]
    error_clipped: dict[str, bool]
    wrench_cmd: dict[str, np.ndarray]
    joint_damping: dict[str, np.ndarray]
    tau_total: dict[str, np.ndarray]
    fault: bool = False
    fault_reason: str = ""
    clamped: bool = False
    limit_active: dict[str, np.ndarray] | None = None

    def copy(self) -> "ImpedanceOutput":
        def cc(c: ArmCommand) -> ArmCommand:
            return ArmCommand(
                q=c.q.copy(), dq=c.dq.copy(), kp=c.kp.copy(), kd=c.kd.copy(), tau=c.tau.copy(),
                tau_requested=c.tau_requested.copy(), clamped=c.clamped.copy(),
            )

        return ImpedanceOutput(
            command={h: cc(c) for h, c in self.command.items()},
            pose_error={h: v.copy() for h, v in self.pose_error.items()},
            error_clipped=dict(self.error_clipped),
            wrench_cmd={h: v.copy() for h, v in self.wrench_cmd.items()},
            joint_damping={h: v.copy() for h, v in self.joint_damping.items()},
            tau_total={h: v.copy() for h, v in self.tau_total.items()},
            fault=self.fault,
            fault_reason=self.fault_reason,
            clamped=self.clamped,
            limit_active=None if self.limit_active is None else {h: v.copy() for h, v in self.limit_active.items()},
        )


class _Work:
    """Per-hand scratch arrays of the step (preallocated), with views into the outputs."""

    def __init__(self, pose_error: np.ndarray):
        self.e_lin = pose_error[:3]
        self.e_ang = pose_error[3:]
        self.w_static = np.zeros(6)
        self.kdv = np.zeros(6)
        self.kdj = np.zeros((6, N_ARM))
        self.x67 = np.zeros((6, N_ARM))
        self.jjt = np.zeros((6, 6))
        self.proj = np.zeros((N_ARM, N_ARM))
        self.m77 = np.zeros((N_ARM, N_ARM))
        self.t7 = np.zeros(N_ARM)
        self.t7b = np.zeros(N_ARM)
        self.kdq = np.zeros(N_ARM)
        self.lo = np.zeros(N_ARM)
        self.hi = np.zeros(N_ARM)


def _new_command() -> ArmCommand:
    z = np.zeros
    return ArmCommand(q=z(N_ARM), dq=z(N_ARM), kp=z(N_ARM), kd=z(N_ARM), tau=z(N_ARM),
                      tau_requested=z(N_ARM), clamped=np.zeros(N_ARM, dtype=bool))


class ImpedanceStep:
    """The impedance law of both palms as a pure step object (no I/O, no clock).

    ``rm`` needs ``torque_limit_motor`` (29,) [N·m] and ``arm_motor_idx[hand]``; ``params`` is an
    :class:`ImpedanceParams`.
    """

    def __init__(self, rm, params: ImpedanceParams | None = None):
        self.params = params = params if params is not None else ImpedanceParams()
        lim = np.asarray(rm.torque_limit_motor, dtype=float)
        self.limit = {h: params.torque_limit_scale * lim[np.asarray(rm.arm_motor_idx[h])] for h in HANDS}
        for h in HANDS:
            if self.limit[h].shape != (N_ARM,) or not np.all(np.isfinite(self.limit[h])) or np.any(self.limit[h] <= 0):
                raise ValueError(f"torque_limit_motor: arm limits must be 7 finite positive values, got {self.limit[h]!r}")
        self.posture = {h: np.asarray(getattr(params.posture_q_rad, h), dtype=float) for h in HANDS}
        self._split = params.damping_mode == "split"
        self._kq = float(params.posture_kp_nm_rad)
        self._dq = float(params.posture_kd_nms_rad)
        self._lam2 = float(params.nullspace_pinv_damping) ** 2
        self._emax = float(params.max_pose_error_m)
        self._rmax = float(params.max_rot_error_rad)
        self._vref = bool(params.reference_twist_damping)
        self._lam2_eye6 = self._lam2 * np.eye(6)
        self._dq_eye7 = self._dq * np.eye(N_ARM)
        self._ones6 = np.ones(6)
        self._ones7 = np.ones(N_ARM)
        self._zeros7 = np.zeros(N_ARM)
        self.out = ImpedanceOutput(
            command={h: _new_command() for h in HANDS},
            pose_error={h: np.zeros(6) for h in HANDS},
            error_clipped={h: False for h in HANDS},
            wrench_cmd={h: np.zeros(6) for h in HANDS},
            joint_damping={h: np.zeros((N_ARM, N_ARM)) for h in HANDS},
            tau_total={h: np.zeros(N_ARM) for h in HANDS},
        )
        self._w = {h: _Work(self.out.pose_error[h]) for h in HANDS}
        self.out.limit_active = {h: np.zeros(N_ARM, dtype=bool) for h in HANDS}
        self._guard = None
        self._guard_acted = {h: False for h in HANDS}  # limit_active may hold a True (act.any() without numpy)
        margin = float(params.limit_margin_rad)
        lo_all = getattr(rm, "q_lower_motor", None)
        hi_all = getattr(rm, "q_upper_motor", None)
        if margin > 0.0 and lo_all is not None and hi_all is not None:
            self._guard = {}
            for h in HANDS:
                idx = np.asarray(rm.arm_motor_idx[h])
                lo, hi = np.asarray(lo_all, dtype=float)[idx], np.asarray(hi_all, dtype=float)[idx]
                if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo < hi)):
                    raise ValueError(f"joint limits of the {h} arm: need finite lower < upper, got {lo!r}, {hi!r}")
                push = float(params.limit_torque_fraction) * self.limit[h]
                self._guard[h] = (lo, hi, (lo + margin).tolist(), (hi - margin).tolist(), push)
            self._inv_margin = 1.0 / margin

    # ------------------------------------------------------------------ step
    def step(self, kin: dict[str, PalmKinematics], target: dict[str, PalmTarget],
             theta: dict[str, Theta]) -> ImpedanceOutput:
        """One 500 Hz tick for both palms; returns the (reused) :class:`ImpedanceOutput`."""
        with np.errstate(invalid="ignore", over="ignore", divide="ignore"):  # non-finite is caught below
            return self._step(kin, target, theta)

    def _step(self, kin, target, theta) -> ImpedanceOutput:
        out = self.out
        any_clamped = False
        try:
            for h in HANDS:
                k, t, th = kin.get(h), target.get(h), theta.get(h)
                if k is None or t is None or th is None:
                    return self._fault(kin, f"missing input for hand {h!r}")
                any_clamped |= self._hand(h, k, t, th)
                # NaN/inf in any input the law reads propagates into tau_requested, kd, q or
                # wrench_cmd (0·NaN and inf·0 are NaN; tau·kd is non-finite if either is); the
                # reference twist, read only with reference_twist_damping, is added.
                c = out.command[h]
                tr = c.tau_requested
                s = tr.dot(c.kd) + c.q.dot(tr) + out.wrench_cmd[h].dot(self._ones6)
                if not self._vref:
                    s += t.twist.dot(self._ones6)
                if not math.isfinite(s):
                    return self._fault(kin, f"non-finite input or result ({h})")
        except (ValueError, TypeError, AttributeError, np.linalg.LinAlgError) as exc:
            return self._fault(kin, f"bad input: {type(exc).__name__}: {exc}")
        out.fault = False
        out.fault_reason = ""
        out.clamped = any_clamped
        return out

    def _hand(self, h: str, k: PalmKinematics, t: PalmTarget, th: Theta) -> bool:
        out, w = self.out, self._w[h]
        cmd = out.command[h]
        J, dq = k.jac, k.dq
        JT = J.T
        e = out.pose_error[h]
        # --- pose error [p_ref − p, log(R_ref Rᵀ)], clipped in norm
        np.subtract(t.pos, k.pos, out=w.e_lin)
        rotation_error(t.rot, k.rot, out=w.e_ang)
        e0, e1, e2, e3, e4, e5 = e.tolist()
        clipped = False
        n = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        if n > self._emax:
            w.e_lin *= self._emax / n
            clipped = True
        n = math.sqrt(e3 * e3 + e4 * e4 + e5 * e5)
        if n > self._rmax:
            w.e_ang *= self._rmax / n
            clipped = True
        out.error_clipped[h] = clipped
        Kd = th.damping
        # --- static Cartesian wrench K e + F_ff (+ Kd v_ref), and the full-law wrench
        # (ndarray.dot is np.dot without the dispatch wrapper: the same product)
        ws = w.w_static
        th.stiffness.dot(e, out=ws)
        ws += th.feedforward
        if self._vref:
            Kd.dot(t.twist, out=w.kdv)
            ws += w.kdv
        Kd.dot(k.twist, out=w.kdv)
        np.subtract(ws, w.kdv, out=out.wrench_cmd[h])
        # --- joint damping D = Jᵀ Kd J + Dq N,  N = I − P,  P = Jᵀ (J Jᵀ + λ² I)⁻¹ J
        D = out.joint_damping[h]
        Kd.dot(J, out=w.kdj)
        JT.dot(w.kdj, out=D)
        J.dot(JT, out=w.jjt)
        w.jjt += self._lam2_eye6
        P = w.proj
        _solve(w.jjt, J, out=w.x67)
        JT.dot(w.x67, out=P)
        if self._dq != 0.0:
            np.multiply(P, -self._dq, out=w.m77)
            w.m77 += self._dq_eye7
            D += w.m77
        # --- host torque: Jᵀ (K e + F_ff) + N Kq (q0 − q) (the task part, guarded at joint limits) + τ_g
        tau = cmd.tau_requested
        JT.dot(ws, out=tau)
        if self._kq != 0.0:
            t7 = w.t7
            np.subtract(self.posture[h], k.q, out=t7)
            t7 *= self._kq
            P.dot(t7, out=w.t7b)
            tau += t7
            tau -= w.t7b
        if self._guard is not None:
            self._limit_guard(h, k.q, tau)
        tau += k.gravity
        # --- damping: driver diagonal (split) or all on the host
        kd = cmd.kd
        kdq = w.kdq  # the driver's damping torque is −kd q̇
        D.dot(dq, out=w.t7)
        tau -= w.t7
        if self._split:
            np.maximum(D.diagonal(), 0.0, out=kd)
            np.multiply(kd, dq, out=kdq)
            tau += kdq  # the driver applies −kd q̇ itself
        else:
            kd.fill(0.0)
            kdq.fill(0.0)
        np.copyto(cmd.q, k.q)
        return self._clamp(h, cmd, kdq)

    def _limit_guard(self, h: str, q: np.ndarray, tau: np.ndarray) -> None:
        """Scale the task torque toward a near limit and push away from it (module docstring)."""
        lo, hi, lo_m, hi_m, push = self._guard[h]
        act = self.out.limit_active[h]
        ql = q.tolist()
        # every joint outside both margins (the common case, checked in C: map/min, no generator)
        if min(map(sub, ql, lo_m)) >= 0.0 and min(map(sub, hi_m, ql)) >= 0.0:
            if self._guard_acted[h]:
                act.fill(False)
                self._guard_acted[h] = False
            return
        self._guard_acted[h] = True
        inv = self._inv_margin
        for i, qi in enumerate(ql):
            if qi < lo_m[i]:  # near the lower limit: "toward" is negative torque
                s = min(max((qi - lo[i]) * inv, 0.0), 1.0)
                if tau[i] < 0.0:
                    tau[i] *= s
                    act[i] = True
                else:
                    act[i] = False
                tau[i] += push[i] * (1.0 - s)
            elif qi > hi_m[i]:  # near the upper limit: "toward" is positive torque
                s = min(max((hi[i] - qi) * inv, 0.0), 1.0)
                if tau[i] > 0.0:
                    tau[i] *= s
                    act[i] = True
                else:
                    act[i] = False
                tau[i] -= push[i] * (1.0 - s)
            else:
                act[i] = False

    def _clamp(self, h: str, cmd: ArmCommand, kdq: np.ndarray) -> bool:
        """Clamp host tau so that tau − kd q̇ stays within ±limit; fills tau, clamped, tau_total.

        ``kdq`` is kd ⊙ q̇ (the driver's damping torque is −kdq).
        """
        w = self._w[h]
        lim = self.limit[h]
        np.add(kdq, lim, out=w.hi)
        np.subtract(kdq, lim, out=w.lo)
        np.maximum(cmd.tau_requested, w.lo, out=cmd.tau)
        np.minimum(cmd.tau, w.hi, out=cmd.tau)
        np.not_equal(cmd.tau, cmd.tau_requested, out=cmd.clamped)
        np.subtract(cmd.tau, kdq, out=self.out.tau_total[h])
        return True in cmd.clamped.tolist()  # any(), without the reduction wrapper

    # ------------------------------------------------------------------ fault
    def _fault(self, kin, reason: str) -> ImpedanceOutput:
        """Safe damping command on both arms (see the module docstring)."""
        out = self.out
        kd_f = float(self.params.fault_kd_nms_rad)
        any_clamped = False
        for h in HANDS:
            cmd = out.command[h]
            k = kin.get(h) if isinstance(kin, dict) else None
            q = k.q if k is not None else None
            g = k.gravity if k is not None else None
            dq = k.dq if k is not None else None
            if q is not None and q.shape == (N_ARM,):
                np.copyto(cmd.q, q)
                cmd.q[~np.isfinite(cmd.q)] = 0.0
            else:
                cmd.q.fill(0.0)
            if g is not None and g.shape == (N_ARM,) and np.all(np.isfinite(g)):
                np.copyto(cmd.tau_requested, g)
            else:
                cmd.tau_requested.fill(0.0)
            cmd.dq.fill(0.0)
            cmd.kp.fill(0.0)
            cmd.kd.fill(kd_f)
            ok_dq = dq is not None and dq.shape == (N_ARM,) and np.all(np.isfinite(dq))
            dq_use = dq if ok_dq else self._zeros7
            w = self._w[h]
            np.multiply(cmd.kd, dq_use, out=w.kdq)
            any_clamped |= self._clamp(h, cmd, w.kdq)
            out.pose_error[h].fill(0.0)
            out.error_clipped[h] = False
            out.wrench_cmd[h].fill(0.0)
            out.joint_damping[h].fill(0.0)
            out.joint_damping[h].flat[::8] = kd_f
        out.fault = True
        out.fault_reason = reason
        out.clamped = any_clamped
        return out
