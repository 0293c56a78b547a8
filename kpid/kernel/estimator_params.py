"""Parameters of the wrench estimator (:class:`EstimatorParams`, the ``[estimator]`` table).

Apart from :mod:`kpid.kernel.estimator` (which re-exports them) so that reading a configuration
does not import numpy.
"""

from __future__ import annotations

from typing import Annotated

import msgspec

from kpid.motor_order import N_ARM
from kpid.params import NonNegative, Params, Positive

__all__ = ["Efficiency", "EstimatorParams", "PerJoint"]

#: One value for all 7 arm joints, or 7 values in G1 arm order; each >= 0. The 7 values are a
#: tuple of any length constrained to 7, not ``tuple[NonNegative, ×7]``: msgspec 0.23 corrupts
#: memory (wrong messages, then a segfault) on a union of a constrained float and a fixed-length tuple.
PerJoint = NonNegative | Annotated[tuple[NonNegative, ...], msgspec.Meta(min_length=N_ARM, max_length=N_ARM)]
#: A transmission efficiency, in (0, 1].
Efficiency = Annotated[float, msgspec.Meta(gt=0, le=1)]


class EstimatorParams(Params):
    """Parameters of the wrench estimator (TOML section ``[estimator]``). SI units in the names.

    Per-joint values (``coulomb_nm``, ``viscous_nms_rad``) are one number for all 7 arm joints or
    7 numbers in G1 arm order (shoulder pitch, roll, yaw, elbow, wrist roll, pitch, yaw), the
    same for both arms. The Coulomb default is the reference G1 model's joint frictionloss.
    ``ema_alpha``, when set, replaces the ``cutoff_hz`` low-pass by a fixed EMA weight per step.
    """

    efficiency_drive: Efficiency = 0.9
    efficiency_back: Efficiency = 0.9
    coulomb_nm: PerJoint = 0.3
    viscous_nms_rad: PerJoint = 0.0
    velocity_eps_rad_s: Positive = 0.05
    reg_force: Positive = 1e-3
    reg_torque: Positive = 1e-2
    cutoff_hz: Positive = 15.0
    ema_alpha: Annotated[float, msgspec.Meta(gt=0, le=1)] | None = None
    bias_samples: Annotated[int, msgspec.Meta(ge=1)] = 200
    limit_margin_rad: NonNegative = 0.05
    #: below this confidence (see :class:`EstimatorOutput`) the hand's estimate is not trusted:
    #: the adaptation holds that hand's parameters instead of following it
    min_confidence: Annotated[float, msgspec.Meta(ge=0, le=1)] = 0.3
    max_force_n: Positive = 200.0
    max_torque_nm: Positive = 30.0

    def efficiency_coefficients(self) -> tuple[float, float]:
        """(a, b) of τ_j = a τ_m + b |τ_m| tanh(q̇/ε)."""
        d, inv_b = float(self.efficiency_drive), 1.0 / float(self.efficiency_back)
        return 0.5 * (d + inv_b), 0.5 * (d - inv_b)
