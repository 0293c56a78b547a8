"""The winch task: turn a hand-winch crank four revolutions with the right hand, hoisting a second G1.

Paper, Sec. "Winch Operation": the robot grasps a winch handle and turns it on its one-DoF circle;
resistance varies within each revolution and grows as the other robot is lifted; excessive force in
the constrained directions impedes rotation, pushes the robot back or loses the grasp. Progress has
five stages: the grasp, then one per completed revolution.

Every number below was chosen from the physical description before any controller ran; none was
tuned on controller outcomes. Units SI; angles in rad.

Geometry (pelvis frame of the stance: x forward, y left, z up)
--------------------------------------------------------------
- Axle horizontal along +y, fixed to the world by a floor stand (post, base plate, gearbox on the
  robot's right of the crank). Crank centre ``CENTRE_PELVIS_M = (0.20, -0.20, 0.12)``: 0.20 m ahead,
  0.20 m right (outside the torso, 0.10 m outside the right shoulder joint at y = -0.10), 0.12 m
  above the pelvis (0.90 m above the floor, 0.17 m below the shoulder). The G1's palm reaches at most
  ~0.46-0.49 m from the shoulder joint (upper arm 0.19 m, forearm to wrist pitch 0.14 m, wrist to palm
  0.126 m), so a 0.30 m handle circle only fits close in front of the chest; the centre was picked by
  a grid search with :mod:`kpid.sim.reach` (ArmIK) for the largest joint-limit margin at the largest
  radius.
- Handle radius ``R`` ~ U(0.12, 0.15) m (randomised). The handle is a rubber sleeve (32 mm diameter,
  95 mm long) spinning freely on its pin, so the hand's orientation need not follow the crank: the
  palm's y axis stays along the axle, its spin about the axle is free.
- The handle starts at the bottom of the circle (6 o'clock), the resting position of an unbalanced
  crank. The robot starts with its right palm on the grip (``initial_q_motor``: the stance, left arm
  at the backend's default, right arm from an ArmIK grip search); ``setup`` then moves the winch so
  the grip sits exactly at the actual palm.
- Reach check (:class:`kpid.sim.reach.GripReach`: ArmIK, 36 angles walked in the turning sense, palm
  y axis along the axle, spin free): R = 0.12 / 0.135 / 0.15 m: residual <= 0.03 mm, every joint
  >= 0.57 / 0.53 / 0.45 rad inside its limits, palm 0.15-0.43 m from the shoulder joint, smallest
  singular value of the palm's position Jacobian >= 0.08 m/rad, palm spin on the handle over
  -1.3 ... 0.5 rad. With 2 cm to spare: R = 0.17 m still reached (>= 0.40 rad), and R = 0.10 m
  (>= 0.61 rad). No arm or leg geom comes within 12 cm of the stand's collision geoms. A *constant*
  palm orientation cannot be held around the circle (42-75 mm of residual for the best fixed
  spins), which is why the contract's rotation is compliant.
- Turning sense: positive crank angle = right-hand rotation about +y: from the bottom the handle
  moves back toward the robot, up, forward over the top and down the front ("clockwise" seen from
  the robot's right, as in the paper). This sense winds the rope in.

Drivetrain and load
-------------------
- Spur-gear stage ``GEAR_RATIO = 4`` and drum radius ``SPOOL_RADIUS_M = 0.04`` (a common small hand
  winch: 4:1, 80 mm drum): the rope is taken up by ``r_s / G = 0.01 m`` per radian of crank, 6.3 cm per
  revolution, 25 cm over the four revolutions.
- Load: the hoisted G1, mass ~ U(30, 35) kg (kpid's G1 model: 33.3 kg), a body on a vertical slide
  with its full mass as inertia (reflected to the crank: m (r_s/G)^2 = 3.3e-3 kg m^2 when the rope is
  taut). It stands on the floor through a compliance: while the rope tightens its weight moves from
  its feet to the rope progressively (legs and harness straps give ~5 cm under its full weight):
  a unilateral spring-damper ``SUPPORT_STIFFNESS_N_M = 6500``, ``SUPPORT_DAMPING_NS_M = 600``
  (damping ratio ~0.65), applied by :meth:`WinchInstance.update` as ``qfrc_applied`` on the slide.
- Rope: a fixed tendon (r_s/G) crank - lift with an upper limit (a one-sided, stiff constraint:
  a rope pulls, never pushes; ``solreflimit`` 5 ms). Slack at the start ~ U(0.02, 0.04) m (0.3-0.6
  revolution free of load). So a trial reads: ~0.5 revolution of friction only, ~0.8 revolution while
  the load's weight transfers to the rope, then ~2.6-3.0 revolutions lifting it (16-19 cm off the ground).
- Tangential handle force needed at full load: m g (r_s/G) / R = 19.6 N (30 kg, R = 0.15 m) to
  28.6 N (35 kg, R = 0.12 m), 23.6 N nominal (32.5 kg, 0.135 m); plus friction (below), the crank's
  own weight (+-2.6 N around the circle) and the high-resistance point. Over 500 seeds the static
  force needed at full load averages 24-35 N over a revolution (median 29 N) and peaks at 29-49 N
  (median 39 N); unloaded, friction alone needs 2-4 N.
- Gear and drum losses: efficiency ``GEAR_EFFICIENCY = 0.90``: the friction grows by 10 % of the
  rope torque.
- No ratchet: the pawl is disengaged (or the winch has none), so the load back-drives the crank
  whenever the hand pushes less than the load torque minus friction; the paper's KPI-fixed failure
  ("the hand reverses") needs a handle that can go back.
- Crank: steel arm 0.28 kg (centre of mass at R/2), handle 0.12 kg at R (gravity torque up to
  0.30-0.38 N·m when the arm is horizontal), gear train and drum reflected inertia 2e-4 kg m^2 (joint armature),
  grease damping 0.02 N·m·s/rad.

Resistance within a revolution (randomised)
-------------------------------------------
Dry friction on the crank joint (MuJoCo ``frictionloss``, re-set by ``update`` at 500 Hz):

    τ_f(θ, T) = (τ0 + (1 - η) T r_s/G) · (1 + a1 cos(θ − φ1) + a2 cos(2θ − φ2)) + bump(θ)

with θ the crank angle from the start, T the rope tension; τ0 ~ U(0.25, 0.45) N·m (1.7-3.7 N at
the handle, an unloaded small winch), a1 ~ U(0.1, 0.3) (once per revolution: a bent shaft /
eccentric bearing), a2 ~ U(0, 0.2) (twice per revolution: an oval gear), phases ~ U(0, 2π); the
high-resistance point (a damaged tooth on the pinion, once per crank revolution) is a raised-cosine
bump at angle θ_h ~ U(0, 2π), half-width ~ U(0.20, 0.35) rad, peak F_h R with F_h ~ U(6, 15) N of
extra tangential force at the handle.

Grasp
-----
A weld between the palm site ``right_palm`` and the handle sleeve's ``winch_grip`` site (activated
in ``setup``; 10 ms time constant, a firm but not rigid grip). The grip fails when, for 10 ms on end
(``GRASP_BREAK_HOLD_S``), the hand's force along the handle exceeds 40 N (the hand slides off the
sleeve: friction-limited), its force across the handle exceeds 80 N (the fingers are pried open:
enclosure-limited), or its torque about the axes across the handle exceeds 4 N·m; the weld is then
deactivated and the trial fails. Forces are the palm's robot-on-environment wrench from the weld
(:meth:`kpid.backend.ground_truth.PalmWrenchTruth.equality_wrench`).

Trial parameters randomised from the seed
-----------------------------------------
Resistance (τ0, a1, φ1, a2, φ2, θ_h, F_h, half-width), load mass, rope slack, handle radius, and the
detector's geometry error: centre error 1-5 cm in the crank plane (random direction), radius error
±(1-5) cm, axis tilt 0-3°. :data:`PARAMS` declares them (names, units, ranges from the constants
below, draw order); ``kpid eval winch --param NAME=VALUE`` / ``NAME=LO:HI`` fixes or re-ranges one
without moving the others' draws (:mod:`kpid.sim.tasks.params`).

Contract
--------
Right hand: a circle about the estimated axis (pelvis frame, +y) through the estimated centre with the
estimated radius, 4 revolutions at 1.2 rad/s, orientation kept (the start orientation; compliant specs
let the wrist follow the handle). Specs: tangent tracking [gain, reference]; tangent_normal
constrained to at most 25 N [gain]; compliant rotation about the palm's x, y, z [gain]. Nominal
duration 4·2π/1.2 + 0.5 = 21.4 s, timeout 60 s; the trial limit ``duration_s`` is 65 s.

A trial
-------
The robot stands (stance and pelvis harness of the backend) with its right hand on the handle at
6 o'clock. The contract's reference circle starts at the hand but, with the detector's errors, lies
3-8 cm off the true circle at its worst point (seeds 0-19; a reference radius up to 5 cm too large
also leaves the arm's reach at the front). The first ~0.3-0.6 revolution needs only friction
(2-4 N); over the next ~0.8 revolution the load's weight moves onto the rope; from ~1.1-1.4
revolutions on the handle needs the full 24-35 N, plus the high point once per revolution, while the
load rises 6.3 cm per revolution. Nominally 21.4 s; ``duration_s`` 65 s of simulated time at most.
``update`` must run at 500 Hz: it applies the load's support force and the crank's friction.

Status
------
progress = (grasped + completed revolutions) / 5 (the grasp stage counts once the weld is active at
the start; a revolution counts once the crank's net angle in the contract's sense has passed it while
the grasp held); success = 4 revolutions with the grasp held; failed = grasp lost, robot fallen
(pelvis below 0.55 m or tilted more than 0.6 rad) or the simulation diverged.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from functools import lru_cache
from pathlib import Path

import mujoco
import numpy as np

from kpid.resources import models_dir
from kpid.sim.tasks.base import TaskError, TaskStatus, trial_seed
from kpid.sim.tasks.params import ParamTable, signed, uniform

SCENE_PATH: Path = models_dir() / "scenes" / "winch.xml"
HAND = "right"

# -- geometry (pelvis frame of the stance) ---------------------------------------------------------
CENTRE_PELVIS_M = (0.20, -0.20, 0.12)
AXIS_PELVIS = (0.0, 1.0, 0.0)
START_DIR_PELVIS = (0.0, 0.0, -1.0)  # the handle starts at the bottom
HANDLE_RADIUS_RANGE_M = (0.12, 0.15)
CRANK_ARM_OFFSET_Y_M = -0.055  # crank arm plane, from the grip centre along the axle
CRANK_ARM_MASS_KG = 0.28
PALM_PLACEMENT_TOL_M = 0.02  # setup refuses a palm farther than this from the grasp point

# -- drivetrain and load -----------------------------------------------------------------------------
SPOOL_RADIUS_M = 0.04
GEAR_RATIO = 4.0
ROPE_PER_RAD_M = SPOOL_RADIUS_M / GEAR_RATIO
GEAR_EFFICIENCY = 0.90
LOAD_MASS_RANGE_KG = (30.0, 35.0)
ROPE_SLACK_RANGE_M = (0.02, 0.04)
SUPPORT_STIFFNESS_N_M = 6500.0
SUPPORT_DAMPING_NS_M = 600.0

# -- resistance ----------------------------------------------------------------------------------------
FRICTION_BASE_RANGE_NM = (0.25, 0.45)
HARMONIC1_AMP_RANGE = (0.10, 0.30)
HARMONIC2_AMP_RANGE = (0.0, 0.20)
HIGH_POINT_FORCE_RANGE_N = (6.0, 15.0)
HIGH_POINT_HALFWIDTH_RANGE_RAD = (0.20, 0.35)

# -- the detector's geometry error ------------------------------------------------------------------------
CENTRE_ERROR_RANGE_M = (0.01, 0.05)
RADIUS_ERROR_RANGE_M = (0.01, 0.05)
AXIS_ERROR_MAX_RAD = math.radians(3.0)

# -- grasp -----------------------------------------------------------------------------------------
GRASP_BREAK_AXIAL_N = 40.0
GRASP_BREAK_RADIAL_N = 80.0
GRASP_BREAK_TORQUE_NM = 4.0
GRASP_BREAK_HOLD_S = 0.010

# -- contract and trial ------------------------------------------------------------------------------
REVOLUTIONS = 4
RATE_RAD_S = 1.2
FORCE_CAP_N = 25.0
TIMEOUT_S = 60.0
MAX_REVISIONS = 3  # stage revisions after a motion ends short of the goal (``revise``)
MIN_REVISION_REVOLUTIONS = 0.02  # a revision turns at least this (7.2°): a tiny remainder still gets done
DURATION_S = 65.0
N_STAGES = 1 + REVOLUTIONS

# -- failure -----------------------------------------------------------------------------------------
PELVIS_MIN_HEIGHT_M = 0.55
PELVIS_MAX_TILT_RAD = 0.6

_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class WinchParams:
    """The randomised parameters of one trial (see the module docstring for the ranges)."""

    seed: int
    handle_radius_m: float
    load_mass_kg: float
    rope_slack_m: float
    friction_base_nm: float
    harmonic1_amp: float
    harmonic1_phase_rad: float
    harmonic2_amp: float
    harmonic2_phase_rad: float
    high_point_angle_rad: float  # crank angle from the start, contract sense, in [0, 2π)
    high_point_force_n: float  # extra tangential handle force at the peak
    high_point_halfwidth_rad: float
    centre_error_m: float  # in the crank plane
    centre_error_dir_rad: float  # direction in the crank plane, from the start direction about the axis
    radius_error_m: float  # signed
    axis_error_rad: float  # tilt of the estimated axis
    axis_error_dir_rad: float

    @classmethod
    def draw(cls, seed: int, overrides: Mapping | None = None) -> "WinchParams":
        """This seed's parameters (:data:`PARAMS`, in its order), ``overrides`` applied
        (:mod:`kpid.sim.tasks.params`: a fixed or re-ranged parameter moves no other's draw)."""
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x57494E4348]))  # "WINCH"
        return cls(seed=int(seed), **PARAMS.draw(rng, overrides))

    def as_dict(self) -> dict:
        return asdict(self)


#: The winch's trial parameters, in draw order (the fields of :class:`WinchParams` after ``seed``);
#: the published ranges are the module constants above. ``kpid eval winch --list-params`` prints it.
PARAMS = ParamTable("winch", (
    uniform("handle_radius_m", "m", HANDLE_RADIUS_RANGE_M, "handle radius: axle to the grip's centre",
            bounds=(0.01, 0.5)),
    uniform("load_mass_kg", "kg", LOAD_MASS_RANGE_KG, "mass of the hoisted load (the second G1)", bounds=(0.1, None)),
    uniform("rope_slack_m", "m", ROPE_SLACK_RANGE_M, "rope slack at the start (the rope takes up 0.063 m per revolution)",
            bounds=(0.0, None)),
    uniform("friction_base_nm", "N·m", FRICTION_BASE_RANGE_NM, "crank dry friction τ0 without load", bounds=(0.0, None)),
    uniform("harmonic1_amp", "1", HARMONIC1_AMP_RANGE, "once-per-revolution friction ripple a1 (fraction of the base)",
            bounds=(0.0, 0.5)),
    uniform("harmonic1_phase_rad", "rad", (0.0, _TWO_PI), "phase φ1 of the once-per-revolution ripple"),
    uniform("harmonic2_amp", "1", HARMONIC2_AMP_RANGE, "twice-per-revolution friction ripple a2 (fraction of the base)",
            bounds=(0.0, 0.5)),
    uniform("harmonic2_phase_rad", "rad", (0.0, _TWO_PI), "phase φ2 of the twice-per-revolution ripple"),
    uniform("high_point_angle_rad", "rad", (0.0, _TWO_PI), "crank angle of the high-resistance point (from the start)"),
    uniform("high_point_force_n", "N", HIGH_POINT_FORCE_RANGE_N, "extra tangential handle force at the high point's peak",
            bounds=(0.0, None)),
    uniform("high_point_halfwidth_rad", "rad", HIGH_POINT_HALFWIDTH_RANGE_RAD, "half-width of the high point",
            bounds=(0.01, math.pi)),
    uniform("centre_error_m", "m", CENTRE_ERROR_RANGE_M, "detector's crank-centre error, in the crank plane",
            bounds=(0.0, None)),
    uniform("centre_error_dir_rad", "rad", (0.0, _TWO_PI), "direction of the centre error, from the start direction"),
    signed("radius_error_m", "m", RADIUS_ERROR_RANGE_M, "detector's handle-radius error, either sign"),
    uniform("axis_error_rad", "rad", (0.0, AXIS_ERROR_MAX_RAD), "tilt of the detector's crank axis (3° at most)",
            bounds=(0.0, 0.5 * math.pi)),
    uniform("axis_error_dir_rad", "rad", (0.0, _TWO_PI), "direction of the axis tilt"),
))


@dataclass(frozen=True)
class Resistance:
    """The crank's dry-friction limit τ_f(θ, T) [N·m] (module docstring, "Resistance")."""

    base_nm: float
    h1_amp: float
    h1_phase: float
    h2_amp: float
    h2_phase: float
    high_angle: float
    high_nm: float
    high_halfwidth: float
    load_loss: float = 1.0 - GEAR_EFFICIENCY
    rope_per_rad_m: float = ROPE_PER_RAD_M

    @classmethod
    def of(cls, p: WinchParams) -> "Resistance":
        return cls(
            base_nm=p.friction_base_nm,
            h1_amp=p.harmonic1_amp,
            h1_phase=p.harmonic1_phase_rad,
            h2_amp=p.harmonic2_amp,
            h2_phase=p.harmonic2_phase_rad,
            high_angle=p.high_point_angle_rad,
            high_nm=p.high_point_force_n * p.handle_radius_m,
            high_halfwidth=p.high_point_halfwidth_rad,
        )

    def shape(self, theta):
        """Angle factor 1 + a1 cos(θ − φ1) + a2 cos(2θ − φ2) (> 0.5 for the drawn amplitudes)."""
        return 1.0 + self.h1_amp * np.cos(theta - self.h1_phase) + self.h2_amp * np.cos(2.0 * theta - self.h2_phase)

    def bump_nm(self, theta):
        """High-resistance point: raised cosine of half-width w and peak high_nm at high_angle."""
        d = np.mod(np.asarray(theta, dtype=float) - self.high_angle + math.pi, _TWO_PI) - math.pi
        x = np.clip(np.abs(d) / self.high_halfwidth, 0.0, 1.0)
        return self.high_nm * 0.5 * (1.0 + np.cos(math.pi * x))

    def friction_nm(self, theta, tension_n=0.0):
        """Friction limit at crank angle θ [rad from the start, contract sense] and rope tension T [N]
        (arrays broadcast)."""
        base = self.base_nm + self.load_loss * np.asarray(tension_n, dtype=float) * self.rope_per_rad_m
        return base * self.shape(theta) + self.bump_nm(theta)

    def friction_at(self, theta: float, tension_n: float) -> float:
        """:meth:`friction_nm` for one angle and tension, in plain floats (the 500 Hz path)."""
        base = self.base_nm + self.load_loss * tension_n * self.rope_per_rad_m
        shape = 1.0 + self.h1_amp * math.cos(theta - self.h1_phase) + self.h2_amp * math.cos(2.0 * theta - self.h2_phase)
        d = abs((theta - self.high_angle + math.pi) % _TWO_PI - math.pi)
        bump = 0.5 * self.high_nm * (1.0 + math.cos(math.pi * d / self.high_halfwidth)) if d < self.high_halfwidth else 0.0
        return base * shape + bump


@lru_cache(maxsize=1)
def _robot_model():
    from kpid.robot_model import RobotModel

    return RobotModel.load()


def stance_q_motor() -> np.ndarray:
    """(29,) the backend's default stance (default SimParams) with its default arms."""
    from kpid.backend.params import SimParams
    from kpid.backend.tracker import stance_q_motor as _stance

    return _stance(SimParams())


def grasp_point_pelvis(radius_m: float) -> np.ndarray:
    """(3,) where the handle starts (the grasp point), pelvis frame [m]."""
    return np.asarray(CENTRE_PELVIS_M) + radius_m * np.asarray(START_DIR_PELVIS)


@lru_cache(maxsize=64)
def _grasp_arm(radius_key: float) -> tuple[float, ...]:
    from kpid.sim.reach import GripReach

    rm = _robot_model()
    sol = GripReach(rm, HAND, stance_q_motor()).grip(grasp_point_pelvis(radius_key), AXIS_PELVIS)
    if not sol.reached:
        raise TaskError("no arm posture reaches the winch's grasp point", sol.pos_error_m)
    return tuple(float(x) for x in sol.q_arm)


def _quat_of_mat(rot: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(rot, dtype=float).reshape(9))
    return q


def _rot_about(axis: np.ndarray, angle: float) -> np.ndarray:
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)


class _Ids:
    """Indices of the scene's named elements in a composed model."""

    def __init__(self, m):
        def get(kind, name):
            i = mujoco.mj_name2id(m, kind, name)
            if i < 0:
                raise TaskError("the model lacks a winch scene element (build the backend with scene=WinchInstance.scene_path)", name)
            return i

        B, J, S, G = mujoco.mjtObj.mjOBJ_BODY, mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_SITE, mujoco.mjtObj.mjOBJ_GEOM
        self.winch = get(B, "winch")
        self.crank_body = get(B, "winch_crank")
        self.handle = get(B, "winch_handle")
        self.load = get(B, "winch_load")
        crank, spin, lift = get(J, "winch_crank"), get(J, "winch_handle_spin"), get(J, "winch_load_lift")
        self.crank_joint, self.lift_joint = crank, lift
        self.crank_q, self.crank_v = int(m.jnt_qposadr[crank]), int(m.jnt_dofadr[crank])
        self.spin_q, self.spin_v = int(m.jnt_qposadr[spin]), int(m.jnt_dofadr[spin])
        self.lift_q, self.lift_v = int(m.jnt_qposadr[lift]), int(m.jnt_dofadr[lift])
        self.grip = get(S, "winch_grip")
        self.palm = get(S, "right_palm")
        self.arm_geom = get(G, "winch_crank_arm")
        self.rope = get(mujoco.mjtObj.mjOBJ_TENDON, "winch_rope")
        self.grasp = get(mujoco.mjtObj.mjOBJ_EQUALITY, "winch_grasp")


class WinchInstance:
    """One winch trial (see the module docstring). Built by :meth:`WinchTask.instance`."""

    scene_path: Path = SCENE_PATH
    duration_s: float = DURATION_S

    def __init__(self, p: WinchParams):
        self.p = p
        self.params = p.as_dict()
        self.resistance = Resistance.of(p)
        self.sense = 1.0  # the contract turns about the crank's own +axis
        self._ids: _Ids | None = None
        self._reset_record()

    def _reset_record(self) -> None:
        self._attached_at_start = False
        self._attached = False
        self._over_since: float | None = None
        self._lost: str = ""
        self._lost_revs: float | None = None
        self._max_revs = 0.0
        self._success_t: float | None = None
        self._max_grasp_force = 0.0
        self._wrench = np.zeros(6)
        self._tension = 0.0
        self._revisions = 0

    # -- trial set-up ------------------------------------------------------------------------------------

    def initial_q_motor(self) -> np.ndarray:
        """(29,) stance legs and waist, default left arm, right palm on the grasp point (grip on the handle)."""
        q = stance_q_motor()
        q[_robot_model().arm_motor_idx[HAND]] = _grasp_arm(round(self.p.handle_radius_m, 9))
        return q

    def setup(self, backend, grasp: bool = True) -> None:
        """Randomise the model for this trial, place the winch at the robot's actual right palm and
        (``grasp``) activate the grasp weld. Call after ``backend.reset(q_motor_init=initial_q_motor())``."""
        m, d = backend.mj_model, backend.mj_data
        ids = self._ids = _Ids(m)
        p = self.p
        R = p.handle_radius_m
        mujoco.mj_kinematics(m, d)
        pel = backend.root_body
        self._pelvis_pos = d.xpos[pel].copy()
        self._pelvis_rot = d.xmat[pel].reshape(3, 3).copy()
        palm_w = d.site_xpos[ids.palm].copy()
        palm_rot = d.site_xmat[ids.palm].reshape(3, 3).copy()
        palm_pel = self._pelvis_rot.T @ (palm_w - self._pelvis_pos)
        off = float(np.linalg.norm(palm_pel - grasp_point_pelvis(R)))
        if off > PALM_PLACEMENT_TOL_M:
            raise TaskError("the right palm is not at the winch's grasp point: reset the backend with initial_q_motor()", round(off, 4))

        # winch frame: level, along the pelvis heading
        yaw = math.atan2(self._pelvis_rot[1, 0], self._pelvis_rot[0, 0])
        Rw = _rot_about((0.0, 0.0, 1.0), yaw)
        self._winch_rot = Rw
        self.axis_world = Rw @ np.asarray(AXIS_PELVIS)
        self._axis_list = self.axis_world.tolist()
        m.body_quat[ids.winch] = _quat_of_mat(Rw)
        m.body_pos[ids.winch] = palm_w - Rw @ (R * np.asarray(START_DIR_PELVIS))
        self.centre_world = m.body_pos[ids.winch].copy()

        # handle radius: handle pin, crank arm geom and inertia
        m.body_pos[ids.handle] = R * np.asarray(START_DIR_PELVIS)
        L = R + 0.03
        m.geom_pos[ids.arm_geom] = (0.0, CRANK_ARM_OFFSET_Y_M, -0.5 * R)
        m.geom_size[ids.arm_geom, 2] = 0.5 * L
        m.body_ipos[ids.crank_body] = (0.0, CRANK_ARM_OFFSET_Y_M, -0.5 * R)
        m.body_mass[ids.crank_body] = CRANK_ARM_MASS_KG
        mk = CRANK_ARM_MASS_KG / 12.0
        m.body_inertia[ids.crank_body] = (mk * (L * L + 0.01**2), mk * (L * L + 0.03**2), mk * (0.03**2 + 0.01**2))
        # the grip site coincides with the palm (same position and orientation) at the start
        m.site_pos[ids.grip] = 0.0
        m.site_quat[ids.grip] = _quat_of_mat(Rw.T @ palm_rot)

        # load and rope
        m.body_mass[ids.load] = p.load_mass_kg
        weight = p.load_mass_kg * float(-m.opt.gravity[2])
        self._rest_lift = -weight / SUPPORT_STIFFNESS_N_M
        m.tendon_range[ids.rope] = (-100.0, -self._rest_lift + p.rope_slack_m)
        adr = int(m.tendon_adr[ids.rope])
        for i in range(adr, adr + int(m.tendon_num[ids.rope])):  # the drivetrain constants govern the rope
            if m.wrap_objid[i] == ids.crank_joint:
                m.wrap_prm[i] = ROPE_PER_RAD_M
            elif m.wrap_objid[i] == ids.lift_joint:
                m.wrap_prm[i] = -1.0
        mujoco.mj_setConst(m, mujoco.MjData(m))  # invweights for the new masses (on scratch data)

        d.qpos[ids.crank_q] = 0.0
        d.qpos[ids.spin_q] = 0.0
        d.qpos[ids.lift_q] = self._rest_lift
        d.qvel[[ids.crank_v, ids.spin_v, ids.lift_v]] = 0.0
        d.qfrc_applied[ids.lift_v] = weight
        d.qfrc_applied[ids.crank_v] = 0.0
        m.dof_frictionloss[ids.crank_v] = float(self.resistance.friction_nm(0.0, 0.0))
        self._reset_record()
        d.eq_active[ids.grasp] = 1 if grasp else 0
        self._attached = self._attached_at_start = bool(grasp)
        mujoco.mj_forward(m, d)

    def _need_setup(self):
        if self._ids is None:
            raise TaskError("call setup(backend) first")
        return self._ids

    # -- the contract ------------------------------------------------------------------------------------

    def estimated_geometry(self) -> tuple[np.ndarray, np.ndarray, float]:
        """The detector's (centre, axis, radius), pelvis frame: the true geometry with this trial's error."""
        self._need_setup()
        p = self.p
        Rp = self._pelvis_rot
        centre = Rp.T @ (self.centre_world - self._pelvis_pos)
        axis = Rp.T @ self.axis_world
        u = Rp.T @ (self._winch_rot @ np.asarray(START_DIR_PELVIS))
        e_dir = _rot_about(axis, p.centre_error_dir_rad) @ u
        centre_est = centre + p.centre_error_m * e_dir
        tilt_dir = _rot_about(axis, p.axis_error_dir_rad) @ u
        axis_est = _rot_about(np.cross(axis, tilt_dir), p.axis_error_rad) @ axis
        return centre_est, axis_est / np.linalg.norm(axis_est), p.handle_radius_m + p.radius_error_m

    def true_geometry(self) -> tuple[np.ndarray, np.ndarray, float]:
        """The true (centre, axis, radius), pelvis frame at setup."""
        self._need_setup()
        Rp = self._pelvis_rot
        return Rp.T @ (self.centre_world - self._pelvis_pos), Rp.T @ self.axis_world, self.p.handle_radius_m

    def contract(self, backend=None):
        """The paper's winch contract for this trial (a validated :class:`kpid.wire.Contract`)."""
        return self._contract(float(REVOLUTIONS), f"winch-{self.p.seed}")

    def revise(self, backend, t_s: float):  # noqa: ARG002 - time kept for the interface
        """The next stage's contract once a stage's motion has ended short of the goal, or None.

        The paper's Verifier checks fresh observations against the goal after each stage and the
        Analyzer revises the remaining motion from the current state. Scripted here: the
        remaining turn is the goal minus the crank's measured net revolutions; the nominal circle
        is the detector's same estimate (same errors), started where the hand is. At most
        ``MAX_REVISIONS`` revisions; none once the goal is met or the grasp is lost. Any remainder
        is revised (success needs the full four revolutions), turning at least
        ``MIN_REVISION_REVOLUTIONS``, so a stage that ends 0.001 revolution short is finished, not
        left; a revision is also asked for when a stage stalls (:mod:`kpid.sim.stages`)."""
        if self._lost or self._success_t is not None or self._revisions >= MAX_REVISIONS:
            return None
        remaining = float(REVOLUTIONS) - self.crank_angle(backend) / _TWO_PI
        if remaining <= 0.0:
            return None
        self._revisions += 1
        return self._contract(max(remaining, MIN_REVISION_REVOLUTIONS), f"winch-{self.p.seed}-r{self._revisions}")

    def _contract(self, revolutions: float, contract_id: str):
        from kpid.wire import (
            AxisDirection,
            CircleMotion,
            Contract,
            HandMotions,
            Spec,
            TangentDirection,
            TangentNormalDirection,
            check_contract,
        )

        centre, axis, radius = self.estimated_geometry()
        motion = CircleMotion(
            centre_m=tuple(float(x) for x in centre),
            axis=tuple(float(x) for x in axis),
            radius_m=float(radius),
            revolutions=float(revolutions),
            rate_rad_s=RATE_RAD_S,
            keep_orientation=True,
            frame="pelvis",
        )
        specs = [
            Spec(name="crank_tangent", hand=HAND, direction=TangentDirection(), requirement="tracking", channels=["gain", "reference"]),
            Spec(
                name="crank_radial_axial",
                hand=HAND,
                direction=TangentNormalDirection(),
                requirement="constrained",
                force_range=(None, FORCE_CAP_N),
                channels=["gain"],
            ),
        ]
        for k, ax in enumerate(((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))):
            specs.append(
                Spec(
                    name=f"wrist_{'xyz'[k]}",
                    hand=HAND,
                    direction=AxisDirection(axis=ax, frame="right_palm"),
                    requirement="compliant",
                    channels=["gain"],
                    space="rotational",
                )
            )
        desc = (
            f"Turn the winch crank {revolutions:.3g} revolutions clockwise (seen from the robot's right: forward over the top, "
            f"about +y) at a moderate rate with the right hand, which holds the handle. Pivot estimated at "
            f"({centre[0]:.2f}, {centre[1]:.2f}, {centre[2]:.2f}) m in the pelvis frame, handle radius about {radius:.2f} m. "
            f"Track along the handle's path and let the reference slow when the crank resists, cap the radial and axial "
            f"push at {FORCE_CAP_N:g} N, keep the wrist soft."
        )
        c = Contract(
            id=contract_id,
            description=desc,
            motions=HandMotions(right=motion),
            specs=specs,
            duration_s=None,
            timeout_s=TIMEOUT_S,
        )
        return check_contract(c)

    # -- per-tick logic -------------------------------------------------------------------------------------

    def crank_angle(self, backend) -> float:
        """Crank angle from the start [rad], in the contract's sense."""
        ids = self._need_setup()
        return self.sense * float(backend.mj_data.qpos[ids.crank_q])

    def rope_tension(self, backend) -> float:
        """Rope tension [N] over the last physics step (0 while slack).

        The rope's limit constraint is the only constraint force on the load's slide, so the tension
        is the slide's generalized constraint force."""
        ids = self._need_setup()
        return max(0.0, float(backend.mj_data.qfrc_constraint[ids.lift_v]))

    def update(self, backend, t_s: float) -> None:
        """500 Hz: the load's support force, the crank's friction at this angle and load, grasp checks."""
        ids = self._need_setup()
        m, d = backend.mj_model, backend.mj_data
        # the load's compliant support (unilateral spring-damper)
        h, hd = float(d.qpos[ids.lift_q]), float(d.qvel[ids.lift_v])
        d.qfrc_applied[ids.lift_v] = max(0.0, -SUPPORT_STIFFNESS_N_M * h - SUPPORT_DAMPING_NS_M * hd) if h < 0.0 else 0.0
        # friction limit at this angle and rope tension
        self._tension = T = self.rope_tension(backend)
        theta = self.crank_angle(backend)
        m.dof_frictionloss[ids.crank_v] = self.resistance.friction_at(theta, T)
        # revolutions and the grasp
        if self._attached:
            self._check_grasp(backend, float(t_s))
        self._count(theta / _TWO_PI, float(t_s))

    def _count(self, revs: float, t_s: float) -> None:
        """Track the furthest net revolution while revolutions count: while the grasp holds, or at all
        times in a trial set up without a grasp (a test mode that can never succeed)."""
        if self._lost:
            return
        if self._attached or not self._attached_at_start:
            self._max_revs = max(self._max_revs, revs)
        if self._attached and self._success_t is None and self._max_revs >= REVOLUTIONS:
            self._success_t = t_s

    def grasp_wrench(self, backend) -> np.ndarray:
        """(6,) the right palm's robot-on-environment wrench [N, N·m] through the grasp weld over the
        last physics step, world frame, torque about the palm point (0 when the weld is inactive).

        ``PalmWrenchTruth.attachment_wrench`` of the grasp weld about ``right_palm``: its constraint
        force mapped to generalized forces and read off the robot's floating-base dofs (closed form)."""
        ids = self._need_setup()
        return backend.truth.attachment_wrench(backend.mj_data, (ids.grasp,), ids.palm, np.zeros(6))

    def _grasp_loads(self, backend) -> tuple[float, float, float, float]:
        """(|f|, |f along the handle|, |f across|, |τ across|) of the palm's weld wrench now."""
        w = self._wrench = self.grasp_wrench(backend)
        fx, fy, fz, tx, ty, tz = w.tolist()
        ax, ay, az = self._axis_list
        fa = fx * ax + fy * ay + fz * az
        ta = tx * ax + ty * ay + tz * az
        f2 = fx * fx + fy * fy + fz * fz
        t2 = tx * tx + ty * ty + tz * tz
        return math.sqrt(f2), abs(fa), math.sqrt(max(0.0, f2 - fa * fa)), math.sqrt(max(0.0, t2 - ta * ta))

    def _check_grasp(self, backend, t_s: float) -> None:
        ids = self._ids
        if not backend.mj_data.eq_active[ids.grasp]:  # released from outside
            self._attached = False
            if not self._lost:
                self._lost = f"grasp lost: the attachment was released at t={t_s:.3f} s"
                self._lost_revs = self._max_revs
            return
        f, fa, fx, tx = self._grasp_loads(backend)
        self._max_grasp_force = max(self._max_grasp_force, f)
        over = []
        if fa > GRASP_BREAK_AXIAL_N:
            over.append(f"force along the handle {fa:.1f} N > {GRASP_BREAK_AXIAL_N:g} N")
        if fx > GRASP_BREAK_RADIAL_N:
            over.append(f"force across the handle {fx:.1f} N > {GRASP_BREAK_RADIAL_N:g} N")
        if tx > GRASP_BREAK_TORQUE_NM:
            over.append(f"torque across the handle {tx:.2f} N·m > {GRASP_BREAK_TORQUE_NM:g} N·m")
        if not over:
            self._over_since = None
            return
        if self._over_since is None:
            self._over_since = t_s
        if t_s - self._over_since >= GRASP_BREAK_HOLD_S - 1e-9:
            backend.mj_data.eq_active[ids.grasp] = 0
            self._attached = False
            self._lost = f"grasp lost at t={t_s:.3f} s: " + "; ".join(over) + f" for {1000 * (t_s - self._over_since):.0f} ms"
            self._lost_revs = self._max_revs

    # -- status -----------------------------------------------------------------------------------------

    def status(self, backend, t_s: float) -> TaskStatus:
        ids = self._need_setup()
        m, d = backend.mj_model, backend.mj_data
        theta = self.crank_angle(backend)
        revs = theta / _TWO_PI
        if self._attached and not d.eq_active[ids.grasp] and not self._lost:
            self._attached = False
            self._lost = f"grasp lost: the attachment was released at t={t_s:.3f} s"
            self._lost_revs = self._max_revs
        attached = self._attached
        self._count(revs, float(t_s))
        counted = self._max_revs if self._lost_revs is None else self._lost_revs
        done_revs = int(min(REVOLUTIONS, math.floor(max(0.0, counted) + 1e-9)))
        stages = (1 if self._attached_at_start else 0) + done_revs
        success = self._success_t is not None

        pel = backend.root_body
        pz = float(d.xpos[pel][2])
        tilt = math.acos(max(-1.0, min(1.0, float(d.xmat[pel][8]))))
        reason, failed = "", False
        if success:
            reason = f"{REVOLUTIONS} revolutions completed at t={self._success_t:.3f} s"
        elif not (np.all(np.isfinite(d.qpos)) and d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number == 0):
            failed, reason = True, "the simulation diverged"
        elif self._lost:
            failed, reason = True, self._lost
        elif pz < PELVIS_MIN_HEIGHT_M or tilt > PELVIS_MAX_TILT_RAD:
            failed, reason = True, f"the robot fell (pelvis at {pz:.2f} m, tilted {tilt:.2f} rad)"

        lift = float(d.qpos[ids.lift_q])
        R = self.p.handle_radius_m
        friction = float(m.dof_frictionloss[ids.crank_v])
        load_torque = self._tension * ROPE_PER_RAD_M
        f = self._wrench[:3]
        a = getattr(self, "axis_world", np.array([0.0, 1.0, 0.0]))
        metrics = {
            "revolutions": revs,
            "max_revolutions": counted,
            "crank_angle_rad": theta,
            "crank_speed_rad_s": self.sense * float(d.qvel[ids.crank_v]),
            "load_height_m": lift - self._rest_lift,
            "load_clearance_m": max(0.0, lift),
            "rope_tension_n": self._tension,
            "load_torque_nm": load_torque,
            "friction_torque_nm": friction,
            "tangential_force_needed_n": (load_torque + friction) / R,
            "grasp_attached": attached,
            "grasp_force_n": float(np.linalg.norm(f)),
            "grasp_axial_force_n": abs(float(f @ a)),
            "grasp_torque_nm": float(np.linalg.norm(self._wrench[3:])),
            "max_grasp_force_n": self._max_grasp_force,
            "pelvis_height_m": pz,
        }
        return TaskStatus(progress=stages / N_STAGES, success=success, failed=failed, reason=reason, metrics=metrics)


class WinchTask:
    """The winch task family: ``instance(seed, overrides)`` draws one trial's parameters."""

    name = "winch"

    def params(self) -> ParamTable:
        """The trial parameters (:data:`PARAMS`)."""
        return PARAMS

    def instance(self, seed: int, overrides: Mapping | None = None) -> WinchInstance:
        """Seed ``seed``'s trial; ``overrides`` ({name: value, "LO:HI", ...}) fix or re-range parameters
        (:meth:`kpid.sim.tasks.params.ParamTable.resolve`; a bad one raises ParamError)."""
        return WinchInstance(WinchParams.draw(trial_seed(seed), overrides))
