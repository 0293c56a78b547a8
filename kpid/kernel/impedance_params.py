"""Parameters of the impedance law (:class:`ImpedanceParams`, the ``[impedance]`` table, and its
null-space :class:`ArmPosture`).

Apart from :mod:`kpid.kernel.impedance` (which re-exports them) so that reading a configuration
does not import numpy.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

import msgspec

from kpid.params import NonNegative, Params, Positive

__all__ = ["DEFAULT_POSTURE_LEFT_RAD", "DEFAULT_POSTURE_RIGHT_RAD", "ArmPosture", "Float7", "ImpedanceParams"]

Float7 = tuple[float, float, float, float, float, float, float]

#: Default left-arm posture [rad], motor order (shoulder pitch, roll, yaw, elbow, wrist roll,
#: pitch, yaw): upper arm slightly abducted, elbow bent ~60° from straight (G1 elbow 0 rad is a
#: right angle, π/2 is straight), wrist neutral. Palm about 0.23 m ahead, 0.25 m beside the pelvis.
DEFAULT_POSTURE_LEFT_RAD: Float7 = (0.0, 0.3, 0.0, 0.6, 0.0, 0.0, 0.0)
#: Mirror image of the left posture (roll and yaw joints change sign).
DEFAULT_POSTURE_RIGHT_RAD: Float7 = (0.0, -0.3, 0.0, 0.6, 0.0, 0.0, 0.0)


def _bounds(name: str, b: tuple[float, float]) -> None:
    if b[0] > b[1]:
        raise ValueError(f"{name}: lower bound above upper bound, got {list(b)!r}")


def _inside(name: str, value: float, b: tuple[float, float], bname: str) -> None:
    if not (b[0] <= value <= b[1]):
        raise ValueError(f"{name}: must lie inside {bname} {list(b)!r}, got {value!r}")


#: A joint angle of the posture [rad].
_Angle = Annotated[float, msgspec.Meta(ge=-2 * math.pi, le=2 * math.pi)]
_Posture7 = tuple[_Angle, _Angle, _Angle, _Angle, _Angle, _Angle, _Angle]


class ArmPosture(Params):
    """Null-space posture per arm [rad], 7 joints in G1 motor order, each within ±2π."""

    left: _Posture7 = DEFAULT_POSTURE_LEFT_RAD
    right: _Posture7 = DEFAULT_POSTURE_RIGHT_RAD


class ImpedanceParams(Params):
    """Parameters of the impedance law (TOML section ``[impedance]``). SI units, named in the fields.

    Stiffness defaults, bounds and compliant targets are the paper's (translational 300 N/m in
    [30, 1000] N/m, soft 100 N/m); the rotational ones are kpid's choice. Damping is critical
    damping (:mod:`kpid.kernel.damping`) of ``apparent_mass_kg`` / ``apparent_inertia_kg_m2`` at
    ``damping_ratio``. The bounds are read by the adaptation step; the impedance step applies
    whatever θ it is given. The stiffness values must lie inside their bounds.
    """

    kp_trans_n_m: Positive = 300.0
    kp_trans_bounds_n_m: tuple[Positive, Positive] = (30.0, 1000.0)
    kp_soft_trans_n_m: Positive = 100.0
    kp_rot_nm_rad: Positive = 10.0
    kp_rot_bounds_nm_rad: tuple[Positive, Positive] = (1.0, 40.0)
    kp_soft_rot_nm_rad: Positive = 3.0
    damping_ratio: Annotated[float, msgspec.Meta(gt=0, le=10)] = 1.0
    apparent_mass_kg: Positive = 1.0
    apparent_inertia_kg_m2: Positive = 0.01
    posture_kp_nm_rad: NonNegative = 5.0
    posture_kd_nms_rad: NonNegative = 0.3
    posture_q_rad: ArmPosture = msgspec.field(default_factory=ArmPosture)
    damping_mode: Literal["split", "host"] = "split"
    #: a fraction of the model's torque limits
    torque_limit_scale: Annotated[float, msgspec.Meta(gt=0, le=1)] = 1.0
    max_pose_error_m: Positive = 0.15
    max_rot_error_rad: Annotated[float, msgspec.Meta(gt=0, le=math.pi)] = 0.8
    nullspace_pinv_damping: Positive = 0.01
    fault_kd_nms_rad: NonNegative = 2.0
    reference_twist_damping: bool = False
    #: joint-limit guard: within this distance [rad] of a position limit (0 = off) ...
    limit_margin_rad: Annotated[float, msgspec.Meta(ge=0, le=0.5)] = 0.10
    #: ... the law's torque toward the limit fades to 0 at the limit, and a torque away from it
    #: grows to this fraction of the joint's torque limit
    limit_torque_fraction: Annotated[float, msgspec.Meta(ge=0, le=0.5)] = 0.10

    def __post_init__(self):
        super().__post_init__()
        for bname, names in (
            ("kp_trans_bounds_n_m", ("kp_trans_n_m", "kp_soft_trans_n_m")),
            ("kp_rot_bounds_nm_rad", ("kp_rot_nm_rad", "kp_soft_rot_nm_rad")),
        ):
            b = getattr(self, bname)
            _bounds(bname, b)
            for name in names:
                _inside(name, getattr(self, name), b, bname)
