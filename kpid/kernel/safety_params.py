"""The limits of the mode-and-safety machine (:class:`SafetyParams`, the ``[safety]`` table).

Apart from :mod:`kpid.kernel.safety` (which re-exports it) so that reading a configuration does
not import numpy.
"""

from __future__ import annotations

from typing import Annotated

import msgspec

from kpid.params import Params

__all__ = ["SafetyParams"]


class SafetyParams(Params):
    """Limits below every controller; exceeding one is a fault (arms to damping). ``[safety]``."""

    stale_state_s: Annotated[float, msgspec.Meta(gt=0, le=1.0)] = 0.05
    stale_loop_s: Annotated[float, msgspec.Meta(gt=0, le=1.0)] = 0.1
    clamp_saturation_s: Annotated[float, msgspec.Meta(gt=0, le=10.0)] = 3.0
    max_palm_speed_m_s: Annotated[float, msgspec.Meta(gt=0, le=10.0)] = 1.5
    max_joint_speed_rad_s: Annotated[float, msgspec.Meta(gt=0, le=50.0)] = 20.0
    max_wrench_n: Annotated[float, msgspec.Meta(gt=0, le=1000.0)] = 150.0
    damping_kd_nms_rad: Annotated[float, msgspec.Meta(ge=0, le=20.0)] = 2.0
    #: An arm motor at or above this temperature [°C] gives a ``warning`` event (not a fault): 20 K
    #: below the simulated drivers' 110 °C cut-off, and the level at which a public G1 deploy stack
    #: warns (see :mod:`kpid.backend.thermal`). The robot's own cut-off is the fault.
    motor_temp_warn_c: Annotated[float, msgspec.Meta(gt=0, le=250.0)] = 90.0
    #: An arm motor's winding at or above this [°C] is a fault (``motor overheat``): 10 K below the
    #: 120 °C above which Unitree's own protection makes a motor passive (unitree_sdk2
    #: terminations.hpp ``motor_winding_overheat``), and never above it.
    motor_temp_fault_c: Annotated[float, msgspec.Meta(gt=0, le=120.0)] = 110.0
    #: An arm motor's casing at or above this [°C] gives a ``warning`` (cause ``casing_temperature``).
    casing_temp_warn_c: Annotated[float, msgspec.Meta(gt=0, le=85.0)] = 75.0
    #: An arm motor's casing at or above this [°C] is a fault: 5 K below Unitree's 85 °C
    #: (terminations.hpp ``motor_casing_overheat``; the casing warms slower than the winding).
    casing_temp_fault_c: Annotated[float, msgspec.Meta(gt=0, le=85.0)] = 80.0
    #: a contract whose progress has not moved this long with a moving hand's lead gate closed has
    #: stalled (a ``stalled`` event, cause ``tracking``; the contract keeps running, a stage loop
    #: revises it)
    stall_s: Annotated[float, msgspec.Meta(gt=0, le=600.0)] = 2.0

    def __post_init__(self):
        super().__post_init__()
        if not self.motor_temp_warn_c < self.motor_temp_fault_c:
            raise ValueError(f"motor_temp_warn_c: must be below motor_temp_fault_c ({self.motor_temp_fault_c:g}), "
                             f"got {self.motor_temp_warn_c!r}")
        if not self.casing_temp_warn_c < self.casing_temp_fault_c:
            raise ValueError(f"casing_temp_warn_c: must be below casing_temp_fault_c ({self.casing_temp_fault_c:g}), "
                             f"got {self.casing_temp_warn_c!r}")
