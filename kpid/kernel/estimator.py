"""The 200 Hz sensorless palm-wrench estimator (paper Sec. III-B, after MCC).

Per arm joint (7 per hand, G1 motor order), from the drivers' ``tau_est`` = motor torque τ_m:

1. **Transmission efficiency by direction.** Output-side joint torque
   ``τ_j = η_d τ_m`` when the motor drives the load (τ_m q̇ > 0) and ``τ_j = τ_m / η_b`` when it
   is back-driven (τ_m q̇ < 0), blended smoothly in q̇ with ``t = tanh(q̇ / ε)``:

       τ_j = a τ_m + b |τ_m| t,   a = (η_d + 1/η_b) / 2,   b = (η_d − 1/η_b) / 2

   (at q̇ = 0 the mean of the two factors; τ_j is continuous in τ_m and q̇).
   :func:`joint_torque_from_motor` is this map, :func:`motor_torque_from_joint` its exact inverse
   (for simulators and tests).
2. **Friction** ``τ_f = F_c t + F_v q̇`` (the torque the joint loses to friction, along q̇).
3. **Quasi-static residual** ``τ_r = τ_j − τ_f − τ_g − bias`` (τ_g: gravity torque from the
   kinematics snapshot, the torque that holds the arm still; bias: from calibration).
4. **Wrench** ``F = argmin ‖W^½ (Jᵀ F − τ_r)‖² + ‖Λ F‖² = (J W Jᵀ + Λ²)⁻¹ J W τ_r`` with
   ``Λ = diag(reg_force·I3, reg_torque·I3)`` (so Λ² = diag(reg_force², …) enters the normal
   equations; reg_force in m, reg_torque dimensionless). With the defaults (1e-3, 1e-2) the
   regularisation bias is < 0.1 N in ordinary G1 arm poses, and the worst noise gain is
   ‖F‖ ≤ ‖τ_r‖ / (2 reg_force); at a straight elbow (σ_min(J) ≈ 0.01) 0.3 N·m of joint-torque
   error reads as up to ~80 N along the arm axis. Raising reg_force to ~0.03 (Λ² ≈ 1e-3)
   trades that for a bias of a few N in ordinary poses. Its norm parts are clipped to
   ``max_force_n`` / ``max_torque_nm`` (flag ``saturated``), then low-pass filtered
   (first order, ``cutoff_hz``, or a fixed ``ema_alpha``), initialised at the first valid sample.

**Joints at a limit.** A joint pressed against its position limit carries the limit's
reaction torque, which no actuator reports, so its row of ``Jᵀ F = τ_r`` is wrong by that much
(measured on the winch: an elbow resting on its limit put 15 N into the palm estimate). With
the joint limits given to :class:`WrenchEstimator`, each joint's row is weighted by
``W_i = clip(d_i / limit_margin_rad, 0, 1)²``, d_i its distance to the nearer limit: 1 in the
interior, 0 on the limit (the remaining six rows still determine the wrench, with the
regulariser where they do not). ``limit_margin_rad = 0`` (or no limits) keeps W = I.

**Sign convention.** The arm's quasi-static balance is ``τ_net = τ_g − Jᵀ F_ext`` with
``F_ext`` the wrench the environment applies to the palm; the estimator returns
``F = −F_ext``, the *robot-on-environment* wrench [N, N·m] at the palm frame origin, in the
kernel's world axes (see :mod:`kpid.kernel.kinematics`). Examples: a palm pressing down on
a table pushes the table along −z, so ``F[2] < 0``; a palm holding a box up from below pushes
the box along +z, so ``F[2] > 0`` (≈ the box's weight, while the box weighs down on the hand).
A simulator comparing to ground truth must take the contact wrench
acting *on the environment* (minus the wrench on the hand), moved to the palm origin, in
the same world axes. ``τ = Jᵀ F`` is the joint torque that produces F statically, exactly
as the impedance law's feed-forward uses it.

**Bias calibration.** :meth:`WrenchEstimator.begin_calibration` starts a free-space hold: the
next ``bias_samples`` valid steps accumulate the joint-space residual (before bias) per hand;
its mean becomes the bias, ``calibrated`` turns True and the filter restarts at the corrected
value. Until then the bias is zero (or the last calibration's).

**Faults.** Non-finite input for a hand (kinematics, tau_est) or a non-positive/non-finite dt
holds that hand's last output and sets ``held[hand]``; nothing non-finite ever comes out.

Pure step object: no I/O, no clock (dt is passed in), deterministic. The output arrays are
owned by the estimator and overwritten by the next step; call ``.copy()`` to keep one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from kpid.kernel.types import HANDS, N_ARM, PalmKinematics
from kpid.kernel.estimator_params import Efficiency, EstimatorParams, PerJoint  # noqa: F401 - defined apart (no numpy for kpid.config), re-exported

try:  # the gufunc behind np.linalg.solve for a vector right-hand side, without the wrapper
    from numpy.linalg import _umath_linalg as _ul

    _solve1 = _ul.solve1
    _solve1(np.eye(2), np.ones(2))
except Exception:  # pragma: no cover - other numpy layouts
    _solve1 = np.linalg.solve

__all__ = [
    "EstimatorParams",
    "EstimatorOutput",
    "WrenchEstimator",
    "joint_torque_from_motor",
    "motor_torque_from_joint",
    "friction_torque",
]

def joint_torque_from_motor(tau_m, dq, params: EstimatorParams) -> np.ndarray:
    """Output-side joint torque τ_j [N·m] from motor torque τ_m [N·m] at joint rate q̇ [rad/s]."""
    a, b = params.efficiency_coefficients()
    tau_m = np.asarray(tau_m, dtype=float)
    t = np.tanh(np.asarray(dq, dtype=float) / params.velocity_eps_rad_s)
    return a * tau_m + b * np.abs(tau_m) * t


def motor_torque_from_joint(tau_j, dq, params: EstimatorParams) -> np.ndarray:
    """Exact inverse of :func:`joint_torque_from_motor`: the τ_m that yields τ_j at q̇.

    The factor ``a + b sign(τ) t`` is positive (it lies between η_d and 1/η_b), so τ_m and τ_j
    share their sign and ``τ_m = τ_j / (a + b sign(τ_j) t)``.
    """
    a, b = params.efficiency_coefficients()
    tau_j = np.asarray(tau_j, dtype=float)
    t = np.tanh(np.asarray(dq, dtype=float) / params.velocity_eps_rad_s)
    return tau_j / (a + b * np.sign(tau_j) * t)


def friction_torque(dq, params: EstimatorParams) -> np.ndarray:
    """Modelled friction τ_f = F_c tanh(q̇/ε) + F_v q̇ [N·m] (the part of τ_j lost to friction)."""
    dq = np.asarray(dq, dtype=float)
    fc = np.broadcast_to(np.asarray(params.coulomb_nm, dtype=float), (N_ARM,))
    fv = np.broadcast_to(np.asarray(params.viscous_nms_rad, dtype=float), (N_ARM,))
    return fc * np.tanh(dq / params.velocity_eps_rad_s) + fv * dq


@dataclass
class EstimatorOutput:
    """One estimator step's result (arrays reused by the estimator; ``.copy()`` to keep).

    Per hand: ``wrench`` (6,) filtered robot-on-environment palm wrench [N, N·m], world frame;
    ``wrench_raw`` (6,) the same before the filter (after the sanity clip); ``residual`` (7,)
    τ_r [N·m] after bias; ``held`` (input was non-finite, outputs are the last ones);
    ``saturated`` (the raw estimate hit max_force_n/max_torque_nm); ``confidence`` in [0, 1]: how
    well the joints still weighted resolve the wrench, sqrt(λ_min(J W Jᵀ) / λ_min(J Jᵀ)) — 1 with
    every joint away from its limits, near 0 when too few remain to determine it.
    ``calibrated``: a bias calibration has completed; ``calibrating``: one is running.
    """

    wrench: dict[str, np.ndarray]
    wrench_raw: dict[str, np.ndarray]
    residual: dict[str, np.ndarray]
    held: dict[str, bool]
    saturated: dict[str, bool]
    calibrated: bool = False
    calibrating: bool = False
    confidence: dict[str, float] | None = None

    def copy(self) -> "EstimatorOutput":
        return EstimatorOutput(
            wrench={h: v.copy() for h, v in self.wrench.items()},
            wrench_raw={h: v.copy() for h, v in self.wrench_raw.items()},
            residual={h: v.copy() for h, v in self.residual.items()},
            held=dict(self.held),
            saturated=dict(self.saturated),
            calibrated=self.calibrated,
            calibrating=self.calibrating,
            confidence=None if self.confidence is None else dict(self.confidence),
        )


class _HandWork:
    def __init__(self):
        self.t = np.zeros(N_ARM)
        self.abs = np.zeros(N_ARM)
        self.tau_j = np.zeros(N_ARM)
        self.tmp = np.zeros(N_ARM)
        self.r_nobias = np.zeros(N_ARM)
        self.jjt = np.zeros((6, 6))
        self.jr = np.zeros(6)
        self.d6 = np.zeros(6)
        self.wt = np.zeros(N_ARM)
        self.jw = np.zeros((6, N_ARM))
        self.bias = np.zeros(N_ARM)
        self.acc = np.zeros(N_ARM)
        self.n_acc = 0
        self.started = False


class WrenchEstimator:
    """Sensorless palm-wrench estimator of both hands (see the module docstring)."""

    def __init__(self, params: EstimatorParams | None = None,
                 joint_limits: dict[str, tuple[np.ndarray, np.ndarray]] | None = None):
        """``joint_limits[hand] = (lower (7,), upper (7,))`` [rad], arm joints in G1 order, turns on
        the down-weighting of joints at their limits (module docstring); None leaves it off."""
        self.params = p = params if params is not None else EstimatorParams()
        self._limits = None
        if joint_limits is not None and p.limit_margin_rad > 0.0:
            self._limits = {}
            for h in HANDS:
                lo, hi = (np.asarray(x, dtype=float).reshape(N_ARM) for x in joint_limits[h])
                if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo < hi)):
                    raise ValueError(f"joint_limits[{h!r}]: need finite lower < upper, got {lo!r}, {hi!r}")
                lo_m, hi_m = lo + p.limit_margin_rad, hi - p.limit_margin_rad
                self._limits[h] = (lo_m, hi_m, lo_m.tolist(), hi_m.tolist())
            self._inv_margin = 1.0 / p.limit_margin_rad
        self._a, self._b = p.efficiency_coefficients()
        self._inv_eps = 1.0 / float(p.velocity_eps_rad_s)
        self._fc = np.broadcast_to(np.asarray(p.coulomb_nm, dtype=float), (N_ARM,)).copy()
        self._fv = np.broadcast_to(np.asarray(p.viscous_nms_rad, dtype=float), (N_ARM,)).copy()
        self._has_fv = bool(np.any(self._fv != 0.0))
        self._lam2 = np.diag([p.reg_force**2] * 3 + [p.reg_torque**2] * 3)
        self._fmax = float(p.max_force_n)
        self._tmax = float(p.max_torque_nm)
        self._w = {h: _HandWork() for h in HANDS}
        self._ones7 = np.ones(N_ARM)
        self._ones6 = np.ones(6)
        self._calibrating = False
        self._calibrated = False
        self.out = EstimatorOutput(
            wrench={h: np.zeros(6) for h in HANDS},
            wrench_raw={h: np.zeros(6) for h in HANDS},
            residual={h: np.zeros(N_ARM) for h in HANDS},
            held={h: False for h in HANDS},
            saturated={h: False for h in HANDS},
            confidence={h: 1.0 for h in HANDS},
        )

    # ------------------------------------------------------------------ calibration
    @property
    def calibrated(self) -> bool:
        return self._calibrated

    @property
    def calibrating(self) -> bool:
        return self._calibrating

    def begin_calibration(self) -> None:
        """Start a bias calibration (hold the arms still in free space for bias_samples steps)."""
        for w in self._w.values():
            w.acc.fill(0.0)
            w.n_acc = 0
        self._calibrating = True

    def bias(self, hand: str) -> np.ndarray:
        """The current joint-torque bias of a hand (7,) [N·m] (a copy)."""
        return self._w[hand].bias.copy()

    def set_bias(self, bias: dict[str, np.ndarray]) -> None:
        """Set the biases directly (e.g. from a stored calibration); marks the estimator calibrated."""
        for h in HANDS:
            b = np.asarray(bias[h], dtype=float)
            if b.shape != (N_ARM,) or not np.all(np.isfinite(b)):
                raise ValueError(f"bias[{h!r}]: must be 7 finite numbers, got {b!r}")
            self._w[h].bias[:] = b
        self._calibrated = True
        self._calibrating = False

    def reset(self) -> None:
        """Forget the filter state (the next valid sample initialises it); keeps the bias."""
        for w in self._w.values():
            w.started = False

    # ------------------------------------------------------------------ step
    def _alpha(self, dt: float) -> float:
        if self.params.ema_alpha is not None:
            return float(self.params.ema_alpha)
        return 1.0 - math.exp(-2.0 * math.pi * self.params.cutoff_hz * dt)

    def step(self, kin: dict[str, PalmKinematics], tau_est_arm: dict[str, np.ndarray], dt: float) -> EstimatorOutput:
        """One estimator tick: ``tau_est_arm[hand]`` (7,) motor torques [N·m], ``dt`` [s] since the last."""
        with np.errstate(invalid="ignore", over="ignore", divide="ignore"):  # non-finite input is held
            return self._step(kin, tau_est_arm, dt)

    def _step(self, kin, tau_est_arm, dt) -> EstimatorOutput:
        out = self.out
        try:
            dt = float(dt)
            dt_ok = math.isfinite(dt) and dt > 0.0
        except (TypeError, ValueError):
            dt_ok = False
        alpha = self._alpha(dt) if dt_ok else 0.0
        for h in HANDS:
            k = kin.get(h) if dt_ok else None
            tau_m = tau_est_arm.get(h) if dt_ok else None
            ok = k is not None and tau_m is not None
            if ok:
                try:
                    ok = self._hand(h, k, np.asarray(tau_m, dtype=float), alpha)
                except (ValueError, TypeError, AttributeError):
                    ok = False
            out.held[h] = not ok
        if self._calibrating and all(w.n_acc >= self.params.bias_samples for w in self._w.values()):
            for h, w in self._w.items():
                w.bias[:] = w.acc / w.n_acc
                w.started = False  # restart the filter at the corrected value next step
            self._calibrating = False
            self._calibrated = True
        out.calibrated = self._calibrated
        out.calibrating = self._calibrating
        return out

    def _confidence(self, J: np.ndarray, jwj: np.ndarray) -> float:
        """How well the weighted rows resolve the palm force, in [0, 1]: per force axis the ratio of
        its noise gain with all seven joints to that with the weighted ones,
        sqrt(((J Jᵀ + Λ²)⁻¹)_ii / ((J W Jᵀ + Λ²)⁻¹)_ii), the smallest of the three."""
        full = np.linalg.inv(J @ J.T + self._lam2)
        part = np.linalg.inv(jwj)
        r = np.diagonal(full)[:3] / np.diagonal(part)[:3]
        return float(min(max(math.sqrt(max(float(r.min()), 0.0)), 0.0), 1.0))

    def _hand(self, h: str, k: PalmKinematics, tau_m: np.ndarray, alpha: float) -> bool:
        """Estimate one hand; returns False (and leaves the outputs untouched) on non-finite input."""
        w, out = self._w[h], self.out
        dq, J = k.dq, k.jac
        if not math.isfinite(tau_m @ self._ones7 + dq @ self._ones7 + k.gravity @ self._ones7
                             + J.ravel() @ J.ravel()):
            return False
        # τ_j = a τ_m + b |τ_m| tanh(q̇/ε)
        t = w.t
        np.multiply(dq, self._inv_eps, out=t)
        np.tanh(t, out=t)
        np.abs(tau_m, out=w.abs)
        w.abs *= t
        w.abs *= self._b
        np.multiply(tau_m, self._a, out=w.tau_j)
        w.tau_j += w.abs
        # τ_r (no bias) = τ_j − F_c t − F_v q̇ − τ_g
        r0 = w.r_nobias
        np.multiply(self._fc, t, out=w.tmp)
        np.subtract(w.tau_j, w.tmp, out=r0)
        if self._has_fv:
            np.multiply(self._fv, dq, out=w.tmp)
            r0 -= w.tmp
        r0 -= k.gravity
        if self._calibrating:
            w.acc += r0
            w.n_acc += 1
        r = out.residual[h]
        np.subtract(r0, w.bias, out=r)
        # F = (J W Jᵀ + Λ²)⁻¹ J W τ_r (W = I unless a joint is within the margin of a limit)
        Jw = J
        conf = 1.0
        if self._limits is not None:
            lo, hi, lo_l, hi_l = self._limits[h]
            q = k.q
            if any(qi < a or qi > b for qi, a, b in zip(q.tolist(), lo_l, hi_l)):
                d = np.minimum(q - lo, hi - q)  # < 0 inside the margin
                np.multiply(d, self._inv_margin, out=w.wt)
                w.wt += 1.0
                np.clip(w.wt, 0.0, 1.0, out=w.wt)
                w.wt *= w.wt
                Jw = np.multiply(J, w.wt, out=w.jw)
        np.dot(Jw, J.T, out=w.jjt)
        w.jjt += self._lam2
        if Jw is not J:  # joints down-weighted: can the rest still resolve the force?
            conf = self._confidence(J, w.jjt)
        out.confidence[h] = conf
        np.dot(Jw, r, out=w.jr)
        raw = out.wrench_raw[h]
        _solve1(w.jjt, w.jr, out=raw)
        f0, f1, f2, m0, m1, m2 = raw.tolist()
        sat = False
        n = math.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
        if n > self._fmax:
            raw[:3] *= self._fmax / n
            sat = True
        n = math.sqrt(m0 * m0 + m1 * m1 + m2 * m2)
        if n > self._tmax:
            raw[3:] *= self._tmax / n
            sat = True
        out.saturated[h] = sat
        # first-order low-pass, started at the first valid sample
        y = out.wrench[h]
        if w.started:
            np.subtract(raw, y, out=w.d6)
            w.d6 *= alpha
            y += w.d6
        else:
            y[:] = raw
            w.started = True
        return True
