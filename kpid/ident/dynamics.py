"""The joint torque the rigid-body model needs for recorded motion: the fit's target.

For every recorded sample, ``τ_model = RNEA(q, q̇, q̈)`` (Pinocchio, the kernel's own robot model,
armature included) restricted to the 14 arm joints. That is the torque the transmissions must put
on the joints *after* friction: ``τ_j − τ_friction = τ_model`` with ``τ_j`` the output-side joint
torque, which the estimator models from the motor torque.

Why inverse dynamics and not only quasi-static segments: the excitation is slow (q̈ ≲ 1 rad/s²)
but not static, and at the shoulder the inertial torque of a moving arm reaches ~0.1 N·m — a third
of the Coulomb friction being identified. RNEA removes it at no cost, so every sample (moving and
still) enters the fit; the dwells of the excitation supply the quasi-static samples.

Inputs and their treatment:

- ``q``, ``q̇`` as measured (motor order → Pinocchio via :meth:`RobotModel.q_pin` / ``v_pin``);
- ``q̈`` is not taken from the robot (the G1's ``ddq`` is not a trustworthy signal): it is the
  derivative of ``q̇`` by a zero-phase Savitzky–Golay filter (cubic, ``window_s`` wide) over the
  uniformly sampled record (offline, so no lag);
- the pelvis: attitude from the IMU quaternion, angular velocity from the gyroscope (the IMU is
  taken as aligned with the pelvis, as on the G1 and in kpid's MJCF), its angular acceleration as
  the filtered derivative of the gyroscope; linear velocity and acceleration zero (the robot stands
  in place; the pelvis moves by millimetres).

The motor torque ``tau_est`` itself is low-passed with a zero-phase Butterworth filter (2nd order,
run forward and backward: no lag) at ``tau_cutoff_hz`` (default 5 Hz, above the excitation's
content of ≲ 1.5 Hz). This matters for the fit: ``τ_m`` is a *regressor*, and its sample noise
(0.1 N·m in the simulator) would bias the efficiency estimates toward zero on joints with small
torques (errors in variables); filtering cuts that noise power ~50-fold.

Samples within ``edge_s`` of the record's ends (where the filter has no two-sided support) are
marked invalid in the returned mask.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from scipy.signal import butter, filtfilt, savgol_filter

from kpid.ident.collect import IdentData
from kpid.kernel.types import HANDS, N_ARM

__all__ = ["ModelTorque", "model_torque", "filtered_derivative", "lowpass_zero_phase"]


class ModelTorque:
    """Arm torques of the model along a record: ``tau[hand]`` (N, 7) [N·m], ``ddq`` (N, 29)
    [rad/s²] (filtered), ``tau_m`` (N, 29) the low-passed ``tau_est`` [N·m], ``valid`` (N,) bool
    (inside the filters' support)."""

    def __init__(self, tau: dict[str, np.ndarray], ddq: np.ndarray, tau_m: np.ndarray, valid: np.ndarray):
        self.tau = tau
        self.ddq = ddq
        self.tau_m = tau_m
        self.valid = valid


def lowpass_zero_phase(x: np.ndarray, dt: float, cutoff_hz: float) -> np.ndarray:
    """2nd-order Butterworth low-pass of ``x`` (N, ...) along axis 0, run forward and backward."""
    nyq = 0.5 / dt
    if not 0.0 < cutoff_hz < nyq:
        raise ValueError(f"tau_cutoff_hz: must be in (0, {nyq}) Hz for samples every {dt} s, got {cutoff_hz!r}")
    b, a = butter(2, cutoff_hz / nyq)
    return filtfilt(b, a, x, axis=0)


def filtered_derivative(x: np.ndarray, dt: float, window_s: float) -> np.ndarray:
    """Zero-phase Savitzky–Golay derivative (cubic) of ``x`` (N, ...) sampled every ``dt`` [s]."""
    n = int(round(window_s / dt)) | 1  # odd
    n = max(n, 5)
    if x.shape[0] < n:
        raise ValueError(f"record too short for the derivative filter: {x.shape[0]} samples < {n}")
    return savgol_filter(x, n, 3, deriv=1, delta=dt, axis=0)


def resample_uniform(data: IdentData, dt: float) -> IdentData:
    """``data`` linearly interpolated onto a uniform grid of step ``dt`` [s] over its time span
    (the derivative filter needs uniform samples; the excitation is slow, ≤ 1 rad/s, so a gap of a
    few samples interpolates well). Quaternions are interpolated componentwise and renormalised."""
    t = data.t_s
    grid = t[0] + dt * np.arange(int(np.floor((t[-1] - t[0]) / dt)) + 1)

    def interp(x):
        return np.column_stack([np.interp(grid, t, x[:, j]) for j in range(x.shape[1])])

    quat = interp(data.imu_quat_wxyz)
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    return IdentData(t_s=grid, q=interp(data.q), dq=interp(data.dq), tau_est=interp(data.tau_est),
                     imu_quat_wxyz=quat, imu_gyro_rad_s=interp(data.imu_gyro_rad_s), q_ref=interp(data.q_ref))


def model_torque(rm, data: IdentData, window_s: float = 0.08, edge_s: float = 0.5,
                 tau_cutoff_hz: float | None = 5.0) -> ModelTorque:
    """RNEA of the recorded motion and the low-passed motor torque (see the module docstring);
    ``rm`` a RobotModel; ``tau_cutoff_hz`` None keeps ``tau_est`` as it is."""
    n = len(data)
    if n < 3:
        raise ValueError(f"record too short: {n} samples")
    dts = np.diff(data.t_s)
    dt = float(np.median(dts))
    if not (dt > 0.0) or np.any(dts <= 0.0):
        raise ValueError(f"sample times must increase (median dt {dt} s)")
    if np.max(np.abs(dts - dt)) > 0.5 * dt:
        raise ValueError(f"samples are not uniformly spaced (median dt {dt} s, max deviation "
                         f"{np.max(np.abs(dts - dt))} s): resample_uniform() them first")
    ddq = filtered_derivative(data.dq, dt, window_s)
    dw = filtered_derivative(data.imu_gyro_rad_s, dt, window_s)
    model = rm.model
    d = model.createData()
    v_idx = {h: np.asarray(rm.arm_v_idx[h]) for h in HANDS}
    tau = {h: np.empty((n, N_ARM)) for h in HANDS}
    a = np.zeros(model.nv)
    for i in range(n):
        q_pin = rm.q_pin(data.q[i], base_quat_wxyz=data.imu_quat_wxyz[i])
        v = rm.v_pin(data.dq[i], base_twist_local=np.concatenate([np.zeros(3), data.imu_gyro_rad_s[i]]))
        a[:] = rm.v_pin(ddq[i], base_twist_local=np.concatenate([np.zeros(3), dw[i]]))
        t = pin.rnea(model, d, q_pin, v, a)
        for h in HANDS:
            tau[h][i] = t[v_idx[h]]
    valid = (data.t_s >= data.t_s[0] + edge_s) & (data.t_s <= data.t_s[-1] - edge_s)
    tau_m = data.tau_est.copy() if tau_cutoff_hz is None else lowpass_zero_phase(data.tau_est, dt, tau_cutoff_hz)
    return ModelTorque(tau, ddq, tau_m, valid)
