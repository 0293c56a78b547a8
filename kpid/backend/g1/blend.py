"""Blending two motor-driver commands so that the driver torque is the blend of the two laws.

The G1 driver applies ``tau + kp (q* − q) + kd (dq* − dq)``. For commands A and B and a weight
``a`` in [0, 1], :func:`blend_into` writes the single command C whose driver torque is, for every
measured q and dq, ``(1 − a) τ_A + a τ_B``:

    kp_C = (1−a) kp_A + a kp_B,           kp_C q*_C  = (1−a) kp_A q*_A  + a kp_B q*_B
    kd_C = (1−a) kd_A + a kd_B,           kd_C dq*_C = (1−a) kd_A dq*_A + a kd_B dq*_B
    tau_C = (1−a) tau_A + a tau_B

(where kp_C = 0, q*_C = the blend of the q*'s; likewise for kd). kpid uses it for the ramp-in from
"hold the measured pose" to the kernel's command, and ``kpid sim-bridge`` for the ``rt/arm_sdk``
blend weight (the robot's own blending law is not documented; this is the natural one).
Arrays are (n,) float, indexed by ``idx`` (a slice or index array); no allocation for slices.
"""

from __future__ import annotations

import numpy as np


def blend_into(out, a_cmd, b_cmd, a: float, idx) -> None:
    """``out[idx] = blend(a_cmd[idx], b_cmd[idx], a)`` for q, dq, tau, kp, kd (objects with those arrays);
    ``out`` may be ``b_cmd`` or ``a_cmd``."""
    w0, w1 = 1.0 - a, a
    kpa, kpb = a_cmd.kp[idx], b_cmd.kp[idx]
    kda, kdb = a_cmd.kd[idx], b_cmd.kd[idx]
    kp = w0 * kpa + w1 * kpb
    kd = w0 * kda + w1 * kdb
    q = _weighted(w0 * kpa, a_cmd.q[idx], w1 * kpb, b_cmd.q[idx], kp, w0 * a_cmd.q[idx] + w1 * b_cmd.q[idx])
    dq = _weighted(w0 * kda, a_cmd.dq[idx], w1 * kdb, b_cmd.dq[idx], kd, w0 * a_cmd.dq[idx] + w1 * b_cmd.dq[idx])
    tau = w0 * a_cmd.tau[idx] + w1 * b_cmd.tau[idx]
    out.kp[idx] = kp
    out.kd[idx] = kd
    out.q[idx] = q
    out.dq[idx] = dq
    out.tau[idx] = tau


def _weighted(ga, xa, gb, xb, g, fallback):
    with np.errstate(invalid="ignore", divide="ignore"):
        r = (ga * xa + gb * xb) / g
    return np.where(g > 1e-9, r, fallback)
