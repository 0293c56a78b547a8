"""Least-squares fit of the wrench estimator's actuator model to measured motor torques.

The estimator (:mod:`kpid.kernel.estimator`) says, per arm joint, that the motor torque ``τ_m``
(the drivers' ``tau_est``) and the joint rate ``q̇`` give the torque left for the rigid body as

    τ_j − τ_f = a τ_m + b |τ_m| t − F_c t − F_v q̇,     t = tanh(q̇ / ε)

with ``a = (η_d + 1/η_b)/2``, ``b = (η_d − 1/η_b)/2``. Equating that to the model torque of the
recorded motion (:mod:`kpid.ident.dynamics`) plus a constant per joint (the ``tau_est`` bias the
estimator calibrates away at run time, ``c``):

    τ_model = a τ_m + b |τ_m| t − F_c t − F_v q̇ − c

is **linear** in ``(a, b, F_c, F_v, c)`` for a fixed ε, so it is solved exactly by linear least
squares — no iteration, no initial guess. Two variants:

- :func:`fit_actuator` (``per_joint=False``, what the config takes): one ``a, b`` for all 14 arm
  joints, ``F_c, F_v, c`` per arm and joint. Solved by eliminating each joint's own parameters
  (Frisch–Waugh–Lovell: project ``τ_model`` and the efficiency regressors onto the orthogonal
  complement of that joint's ``[t, q̇, 1]``), stacking the joints, solving the 2-parameter problem,
  then back-substituting per joint. Identical to the one big least-squares problem.
- ``per_joint=True``: ``a, b`` per arm and joint too (a diagnostic: on a robot whose joints differ
  it shows how much per-joint efficiencies would buy).

From ``a, b``: ``η_d = a + b``, ``η_b = 1 / (a − b)``. Negative friction estimates are reported as
fitted and clipped at 0 only by :meth:`ActuatorFit.estimator_params` (the estimator needs ≥ 0).

Residual: ``τ_model − model(τ_m, q̇)`` over all fitted samples, RMS per joint and overall [N·m];
:func:`residual_rms` gives the same figure for any :class:`EstimatorParams` (offsets re-fitted,
as the run-time bias calibration would), so a fit can be compared with the defaults on the
same data.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import msgspec
import numpy as np

from kpid.kernel.estimator import EstimatorParams
from kpid.kernel.types import HANDS, N_ARM

__all__ = ["FitInput", "ActuatorFit", "fit_actuator", "residual_rms", "fit_input"]


@dataclass
class FitInput:
    """What the fit consumes, per hand (M, 7) arrays over M samples: ``tau_m`` motor torque
    [N·m], ``dq`` joint rate [rad/s], ``tau_model`` model torque [N·m]; ``use`` (M, 7) bool:
    which samples of each joint enter the fit (None: all)."""

    tau_m: dict[str, np.ndarray]
    dq: dict[str, np.ndarray]
    tau_model: dict[str, np.ndarray]
    use: dict[str, np.ndarray] | None = None

    def used(self, hand: str, j: int) -> np.ndarray:
        """Row selector of joint ``j`` of ``hand`` (a slice of all rows when ``use`` is None)."""
        return slice(None) if self.use is None else self.use[hand][:, j]

    @property
    def n_samples(self) -> int:
        return int(self.tau_m[HANDS[0]].shape[0])


def fit_input(rm, data, model, min_speed_rad_s: float = 0.0, mask: np.ndarray | None = None) -> FitInput:
    """Pick the arm columns of an :class:`~kpid.ident.collect.IdentData` (``dq``) and its
    :class:`~kpid.ident.dynamics.ModelTorque` (model torque, filtered motor torque) over the
    valid samples (and ``mask`` (N,)); per joint, only samples moving at
    ``|q̇| >= min_speed_rad_s`` are used."""
    sel = model.valid if mask is None else (model.valid & mask)
    idx = {h: np.asarray(rm.arm_motor_idx[h]) for h in HANDS}
    dq = {h: data.dq[sel][:, idx[h]] for h in HANDS}
    return FitInput(
        tau_m={h: model.tau_m[sel][:, idx[h]] for h in HANDS},
        dq=dq,
        tau_model={h: model.tau[h][sel] for h in HANDS},
        use={h: np.abs(dq[h]) >= min_speed_rad_s for h in HANDS},
    )


@dataclass
class ActuatorFit:
    """Result of :func:`fit_actuator`. Per arm-joint arrays are ``dict[hand, (7,)]``.

    ``a``, ``b``: efficiency coefficients (floats, or per-joint dicts when ``per_joint``);
    ``efficiency_joints``: per hand (7,) bool, the joints that informed them;
    ``efficiency_drive`` / ``efficiency_back`` likewise; ``coulomb_nm``, ``viscous_nms_rad``,
    ``offset_nm`` (the constant c); ``residual_rms_nm`` per joint, ``residual_rms_total_nm``;
    ``tau_model_rms_nm`` per joint (the scale of what was fitted); ``velocity_eps_rad_s`` used;
    ``n_samples``: joint samples fitted (summed over the 14 joints); ``condition``: condition number of the stacked efficiency regressors.
    """

    a: float | dict
    b: float | dict
    efficiency_joints: dict
    efficiency_drive: float | dict
    efficiency_back: float | dict
    coulomb_nm: dict
    viscous_nms_rad: dict
    offset_nm: dict
    residual_rms_nm: dict
    residual_rms_total_nm: float
    tau_model_rms_nm: dict
    velocity_eps_rad_s: float
    n_samples: int
    per_joint: bool
    condition: float

    def estimator_params(self, base: EstimatorParams | None = None) -> EstimatorParams:
        """``base`` (default :class:`EstimatorParams`) with the fitted efficiencies, friction and ε.

        Friction is the mean of both arms per joint (the config takes one set), clipped at 0;
        efficiencies are capped at 1. Only for a global (``per_joint=False``) fit.
        """
        if self.per_joint:
            raise ValueError("per_joint fits have no single efficiency; fit with per_joint=False")
        base = base if base is not None else EstimatorParams()
        fc = np.maximum(0.5 * (self.coulomb_nm["left"] + self.coulomb_nm["right"]), 0.0)
        fv = np.maximum(0.5 * (self.viscous_nms_rad["left"] + self.viscous_nms_rad["right"]), 0.0)
        return msgspec.structs.replace(
            base,
            efficiency_drive=float(min(self.efficiency_drive, 1.0)),
            efficiency_back=float(min(self.efficiency_back, 1.0)),
            coulomb_nm=tuple(round(float(x), 4) for x in fc),
            viscous_nms_rad=tuple(round(float(x), 4) for x in fv),
            velocity_eps_rad_s=float(self.velocity_eps_rad_s),
        )


def _efficiencies(a, b):
    d = a + b
    inv_b = a - b
    return d, (1.0 / inv_b if inv_b > 0.0 else math.inf)


def _friction_columns(dq: np.ndarray, eps: float) -> np.ndarray:
    """(M, 3) regressors of −F_c, −F_v, −c: [t, q̇, 1] (signs folded into the coefficients)."""
    return np.column_stack([np.tanh(dq / eps), dq, np.ones_like(dq)])


def _eff_columns(tau_m: np.ndarray, dq: np.ndarray, eps: float) -> np.ndarray:
    return np.column_stack([tau_m, np.abs(tau_m) * np.tanh(dq / eps)])


def fit_actuator(inp: FitInput, velocity_eps_rad_s: float = 0.05, per_joint: bool = False,
                 min_torque_rms_nm: float = 0.5) -> ActuatorFit:
    """Fit the estimator's actuator model (module docstring) at the given ε [rad/s].

    ``min_torque_rms_nm``: in a global fit only joints whose model torque has at least this RMS
    over their fitted samples inform the shared ``a, b`` (on the G1's wrists the load is a few
    tenths of a N·m, about friction's size, so their efficiency is not observable); every joint
    still gets its own friction and offset given the shared ``a, b``. If no joint qualifies,
    all are used.
    """
    eps = float(velocity_eps_rad_s)
    if not (math.isfinite(eps) and eps > 0.0):
        raise ValueError(f"velocity_eps_rad_s: must be finite and > 0, got {eps!r}")
    keys = [(h, j) for h in HANDS for j in range(N_ARM)]
    rows = {key: inp.used(*key) for key in keys}
    dq = {(h, j): inp.dq[h][rows[(h, j)], j] for (h, j) in keys}
    counts = {key: int(v.shape[0]) for key, v in dq.items()}
    if min(counts.values()) < 10:
        key = min(counts, key=counts.get)
        raise ValueError(f"too few samples to fit {key[0]} arm joint {key[1]}: {counts[key]}")
    m = sum(counts.values())
    Xf = {key: _friction_columns(dq[key], eps) for key in keys}
    Xe = {(h, j): _eff_columns(inp.tau_m[h][rows[(h, j)], j], dq[(h, j)], eps) for (h, j) in keys}
    Y = {(h, j): inp.tau_model[h][rows[(h, j)], j] for (h, j) in keys}
    coef_e: dict = {}
    cond = 0.0
    if per_joint:
        for key in keys:
            X = np.column_stack([Xe[key], Xf[key]])
            sol = np.linalg.lstsq(X, Y[key], rcond=None)[0]
            coef_e[key] = sol[:2]
            cond = max(cond, float(np.linalg.cond(X)))
    else:
        rms = {key: math.sqrt(float(Y[key] @ Y[key]) / Y[key].size) for key in keys}
        eff_keys = [key for key in keys if rms[key] >= min_torque_rms_nm] or keys
        rows_x, rows_y = [], []
        for key in eff_keys:
            q, _ = np.linalg.qr(Xf[key])  # orthonormal basis of the joint's own regressors
            rows_x.append(Xe[key] - q @ (q.T @ Xe[key]))
            rows_y.append(Y[key] - q @ (q.T @ Y[key]))
        X = np.vstack(rows_x)
        sol = np.linalg.lstsq(X, np.concatenate(rows_y), rcond=None)[0]
        cond = float(np.linalg.cond(X))
        coef_e = {key: sol for key in keys}
    fc = {h: np.zeros(N_ARM) for h in HANDS}
    fv = {h: np.zeros(N_ARM) for h in HANDS}
    off = {h: np.zeros(N_ARM) for h in HANDS}
    res = {h: np.zeros(N_ARM) for h in HANDS}
    scale = {h: np.zeros(N_ARM) for h in HANDS}
    ss, nn = 0.0, 0
    for (h, j) in keys:
        y_rest = Y[(h, j)] - Xe[(h, j)] @ coef_e[(h, j)]
        cf = np.linalg.lstsq(Xf[(h, j)], y_rest, rcond=None)[0]
        fc[h][j], fv[h][j], off[h][j] = -cf[0], -cf[1], -cf[2]
        r = y_rest - Xf[(h, j)] @ cf
        res[h][j] = math.sqrt(float(r @ r) / r.size)
        scale[h][j] = math.sqrt(float(Y[(h, j)] @ Y[(h, j)]) / r.size)
        ss += float(r @ r)
        nn += r.size
    if per_joint:
        a = {h: np.array([coef_e[(h, j)][0] for j in range(N_ARM)]) for h in HANDS}
        b = {h: np.array([coef_e[(h, j)][1] for j in range(N_ARM)]) for h in HANDS}
        ed = {h: a[h] + b[h] for h in HANDS}
        eb = {h: np.where(a[h] - b[h] > 0.0, 1.0 / np.maximum(a[h] - b[h], 1e-12), np.inf) for h in HANDS}
    else:
        a, b = float(sol[0]), float(sol[1])
        ed, eb = _efficiencies(a, b)
    used = {h: np.array([(h, j) in eff_keys for j in range(N_ARM)]) for h in HANDS} if not per_joint else \
        {h: np.ones(N_ARM, dtype=bool) for h in HANDS}
    return ActuatorFit(
        a=a, b=b, efficiency_joints=used, efficiency_drive=ed, efficiency_back=eb,
        coulomb_nm=fc, viscous_nms_rad=fv, offset_nm=off,
        residual_rms_nm=res, residual_rms_total_nm=math.sqrt(ss / nn), tau_model_rms_nm=scale,
        velocity_eps_rad_s=eps, n_samples=m, per_joint=per_joint, condition=cond,
    )


def residual_rms(inp: FitInput, params: EstimatorParams, all_samples: bool = False) -> tuple[float, dict]:
    """(overall, per-hand (7,)) RMS [N·m] of ``τ_model − (τ_j − τ_f)`` under ``params`` over the
    fitted samples (``all_samples``: every sample, standstill included), with each joint's mean
    removed (the run-time bias calibration's job)."""
    from kpid.kernel.estimator import friction_torque, joint_torque_from_motor

    per = {h: np.zeros(N_ARM) for h in HANDS}
    ss, nn = 0.0, 0
    for h in HANDS:
        r_all = joint_torque_from_motor(inp.tau_m[h], inp.dq[h], params) - friction_torque(inp.dq[h], params) - inp.tau_model[h]
        for j in range(N_ARM):
            r = r_all[:, j] if all_samples else r_all[inp.used(h, j), j]
            r = r - r.mean()
            per[h][j] = math.sqrt(float(r @ r) / max(r.size, 1))
            ss += float(r @ r)
            nn += r.size
    return math.sqrt(ss / max(nn, 1)), per
