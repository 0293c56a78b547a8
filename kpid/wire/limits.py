"""Bounds that kpid's wire messages are checked against (one place, SI units).

The JSON Schemas in ``schemas/`` are generated from the same numbers, so a client that
validates against the schema sees the same limits as kpid.
"""

from __future__ import annotations

WIRE_VERSION = 1
"""Version of the wire messages this kpid writes and the newest it reads."""

MAX_MESSAGE_BYTES = 1 << 20
"""Largest contract or reference kpid decodes [bytes]."""
MAX_NESTING = 16
"""Deepest nesting of objects and arrays in a rejected message that kpid parses further (a valid
contract nests at most 6 deep); deeper ones are rejected at the container that crosses it."""

ID_MAX_LEN = 64
ID_PATTERN = r"^[A-Za-z0-9_.:-]+$"
"""Contract ids and spec names: letters, digits and ``_ . : -``."""
DESCRIPTION_MAX_LEN = 2000
REASON_MAX_LEN = 500
ROBOT_MAX_LEN = 64
ROBOT_PATTERN = r"^[a-z0-9_-]+$"

MAX_ISSUES = 100
"""Most problems listed in one rejection (the rest are counted)."""

MAX_SPECS = 32
MAX_WAYPOINTS = 256

POS_MAX_M = 10.0
"""|coordinate| of any position or offset [m] (arms reach < 1 m; this only catches nonsense)."""
UNIT_COMPONENT_MAX = 1.001
"""|component| of a unit vector or quaternion before the norm check."""
UNIT_NORM_TOL = 1e-3
"""A unit vector or quaternion is accepted when | |n| - 1 | <= this, then normalised."""

SPEED_MAX_M_S = 2.0
"""Largest commanded palm speed of a line or waypoint segment [m/s]."""
RATE_MAX_RAD_S = 10.0
"""Largest angular rate of a circle motion [rad/s]."""
LIN_VEL_MAX_M_S = 10.0
"""|component| of a streamed linear velocity [m/s]."""
ANG_VEL_MAX_RAD_S = 50.0
"""|component| of a streamed angular velocity [rad/s]."""
DURATION_MAX_S = 3600.0
"""Longest duration, timeout or waypoint time [s]."""
STALENESS_MAX_S = 5.0
STALENESS_DEFAULT_S = 0.2
RADIUS_MAX_M = 1.5
REVOLUTIONS_MAX = 100.0
ANGLE_MAX_RAD = 2 * 3.141592653589793 * REVOLUTIONS_MAX

FORCE_MAX_N = 500.0
"""|bound| of a translational force range [N]."""
TORQUE_MAX_NM = 50.0
#: Largest stiffness a spec may ask for: translational [N/m] and rotational [N·m/rad] (the kernel
#: then clips to its own bounds, ``[impedance] kp_*_bounds``).
STIFFNESS_MAX_N_M = 5000.0
STIFFNESS_MAX_NM_RAD = 500.0
"""|bound| of a rotational (torque) range [N·m]."""

# ----------------------------------------------------------------------------- acceptance limits
# (issue 15 §1–§2) Checked by kpid.wire.validate's rules, not in the JSON Schemas: what the robot
# cannot or must not do. Two more come from the daemon's configuration when the caller passes its
# ``[safety]`` table (the daemon, ``kpid try``): nominal speeds <= ``max_palm_speed_m_s`` and
# translational force bounds within ±``max_wrench_n``.

REACH_RADIUS_M = 1.0
"""Largest distance [m] of a palm position from the pelvis origin, for positions in the
``pelvis``, ``world`` and ``torso`` frames (all three have their origin at, or 4 cm from, the
pelvis). The G1's shoulder is 0.31 m from the pelvis origin and its arm reaches ~0.45 m to the
palm, so no palm gets beyond ~0.76 m; 1.0 m leaves room for the waist and is still a cheap bound
(the full feasibility check is the agent's). Positions and offsets in a palm frame
(``left_palm``/``right_palm``) are only bounded by 2 x this (the workspace's span): where the palm
will be when the contract starts is not known at validation."""
MOTION_DURATION_MAX_S = 600.0
"""Longest nominal time of one motion [s]: a line's ``duration_s``, a waypoint's ``time_s``, the
time a speed-timed waypoint path or a circle (angle / rate) takes. Ten minutes is far above any
task's (the longest, the writing's, is ~30 s) and bounds what a core's construction may cost."""
TIME_MIN_S = 0.01
"""Shortest ``duration_s`` / ``timeout_s`` of a contract and ``duration_s`` of a line [s]: five
500 Hz ticks; anything shorter cannot be executed (``timeout_s: 5e-324`` was accepted)."""
SPEED_MIN_M_S = 1e-3
"""Slowest ``speed_m_s`` of a line or waypoint [m/s] (1 mm/s; 1e-300 crashed the compile, 1e-6
asked for a 38 GiB table)."""
PALM_REACH_M = 0.76
"""Farthest a palm gets from the pelvis origin [m] (shoulder 0.31 m + arm 0.45 m): what the
acceptance checks assume of a palm's start position when a motion depends on it (a circle with no
``radius_m`` takes the palm's distance to its axis)."""
CIRCLE_RADIUS_MIN_M = 1e-3
"""Smallest circle radius [m] (the kernel's circle core refuses a start on the axis line below it)."""
PALM_TORQUE_MAX_NM = 26.0
"""|bound| of a rotational (torque) force range [N·m]. A pure moment m at the palm loads each arm
joint with a_i·m (a_i its axis); the G1's wrist roll, pitch and yaw axes are orthogonal and their
motors give 25, 5 and 5 N·m (``actuatorfrcrange`` in kpid/models/g1.xml), so no palm moment
beyond √(25² + 5² + 5²) ≈ 26 N·m can be held. The safety table has no torque limit; this is it."""
MIN_JERK_PEAK = 1.875
"""Peak / mean speed of a minimum-jerk profile (a line's): the palm-speed limit applies to the
peak, so a line's mean ``speed_m_s`` (or offset / ``duration_s``) may be at most limit / 1.875."""
