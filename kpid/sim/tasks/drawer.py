"""The drawer task: pull a loaded kitchen drawer open 20-30 cm with the right hand on its bar pull.

Issue 11 §2: "A drawer on a prismatic joint with stiction and randomised friction; the commanded
pull direction off by up to 10°, the handle position off by 1–3 cm. Contract: tracking along the
pull, compliant across it. Success: opened to the target (20–30 cm) without losing the grasp."
(The paper shows drawer opening under teleoperation only, without numbers; everything below is
reasoned from the physical description.) Scene: ``kpid/models/scenes/drawer.xml``.

Every number below was chosen from that description and the arm's reach before any of kpid's
controllers ran on this scene; none was tuned on controller outcomes. Units SI, angles in rad,
the pelvis frame of the stance (x forward, y left, z up; the pelvis 0.784 m above the floor).

Geometry
--------
- A kitchen base cabinet (0.45 m wide, 0.50 m deep, worktop 0.923 m above the floor) stands in
  front of the robot, to the right of its midline, facing it; its top drawer slides straight
  toward the robot (the pull direction is the pelvis's −x). The drawer: a box 0.40 × 0.40 × 0.13 m
  behind an overlay front 0.44 × 0.16 m, on full-extension runners with 0.40 m of travel (a
  closed stop at 0 and an open stop at 0.40 m).
- Handle: a steel bar pull, 12 mm diameter, 160 mm between its posts, its axis 32 mm off the
  front (a common 160 mm kitchen pull), horizontal across the drawer, at the front's middle.
- Hand: the **right** hand. The cabinet stands to the robot's right (the bar's middle 0.20 m right
  of the pelvis, outside the torso, 0.10 m outside the right shoulder joint), so the pulled hand's
  path runs beside the torso, not across it; the right arm is the one on that side.
- Grasp: palm down, fingers toward the cabinet, hooked over the bar (the way people take a bar
  pull). kpid's G1 hand is a block 13 × 6.7 × 10.6 cm whose palm surface is 4.5 cm from the palm
  point; the palm point sits 6.0 cm behind the bar's axis and 5.1 cm above it (the palm surface
  rests on the bar, the block's front end 2 mm short of the drawer front). Palm point at the
  closed drawer: :data:`GRASP_PELVIS_M` = (0.35, −0.20, 0.10) m (the bar 0.049 m above the pelvis,
  0.833 m above the floor: the top drawer of a 0.92 m cabinet; its front 0.44 m ahead of the pelvis).
- Reach (:class:`kpid.sim.reach.GripReach`, ArmIK, palm down and fingers forward, stance legs,
  walked in small steps with warm starts): the palm point is reached (residual < 1 mm) with every
  joint more than 0.5 rad inside its limits from the closed drawer's grip, 0.35 m ahead of the
  pelvis, to 0.02 m ahead (0.33 m pulled: the largest target plus the detector's 3 cm), and 5 cm
  pushed in; the commander's line targets with their errors (seeds 0-19) with > 0.3 rad; 0.42 m
  ahead (7 cm farther than the closed grip) is out of reach, which is why the cabinet is no
  farther. Measured by ``tests/test_drawer_scene.py``.

The drawer and its runners (randomised)
---------------------------------------
- Moving mass m ~ U(2, 5) kg: the drawer box (~1.5 kg of 12 mm board and runners' inner
  members) with its contents (cutlery, utensils: 0.5-3.5 kg).
- Runner friction, Coulomb with stiction: breakaway (static) force F_s = μ_s m g with
  μ_s ~ U(0.20, 0.40) (wood or nylon runners on wood or epoxy-coated steel: static coefficients
  0.2-0.5; the range keeps F_s at 3.9-19.6 N, under the 22.2 N that ADA §309.4 allows an operable
  part), sliding force F_k = r F_s with r ~ U(0.5, 0.8) (the kinetic-to-static ratio of dry
  wood/plastic pairs). The friction limit follows a Stribeck curve in the drawer's speed v,
  F_f(v) = F_k + (F_s − F_k) exp(−(v / v_s)²) with v_s = 5 mm/s (Stribeck speeds of dry and
  boundary-lubricated sliding are millimetres per second), re-set by :meth:`DrawerInstance.update`
  at 500 Hz as the slide's MuJoCo ``frictionloss`` (whose constraint holds the drawer still while
  the pull stays below the limit); plus grease/roller viscous drag 1 N·s/m. A pull above F_s
  breaks the drawer away; it then slides on F_k (it jumps: F_s − F_k = 1-10 N of surplus).
  Nothing else acts along the slide: it is horizontal.

Grasp
-----
A weld between the palm site ``right_palm`` and the handle's ``drawer_grip`` site (activated in
``setup`` with the grip site on the actual palm, both frames equal; 10 ms time constant, as the
winch's grip). The grip site is on a link that pivots about the bar's axis (hinge
``drawer_grip_roll``, dry friction :data:`GRIP_ROLL_FRICTION_NM` = 0.2 N·m: ~40 N of squeeze at
μ ≈ 0.7 on the bar's 6 mm radius): a hand hooked on a round bar can turn about it, so the wrist,
not the grip, holds the moment of a pull through the bar about the palm point (5.1 cm above it).
The grasp fails when, for 10 ms on end (:data:`GRASP_BREAK_HOLD_S`), the hand's force **along the
bar** exceeds 30 N (the hand slides along the smooth 12 mm bar and off it: friction-limited, a Dex3
grip of ~40 N total squeeze at μ ≈ 0.7), its force **across the bar** (pulling it or prying at it:
the plane normal to the bar's axis) exceeds 80 N (the curled fingers are pried open:
enclosure-limited, the winch's number for the same hand), or its torque at the bar's axis **about
an axis across the bar** exceeds 4 N·m (the hand twists off the bar, the winch's number); or at
once when the hand has turned more than :data:`GRIP_ROLL_OFF_RAD` = 0.6 rad (34°) about the bar
(the block's front, the curled fingers, reaches 3 cm past the bar's axis: turned that far the
fingertips clear the bar or the palm lifts off it). Loads are the palm's robot-on-environment weld
wrench (:meth:`kpid.backend.ground_truth.PalmWrenchTruth.attachment_wrench`), its torque moved from
the palm point to the bar's axis. The weld is then deactivated and the trial fails.

The detector (randomised)
-------------------------
The commander sees the handle through a detector: the grip point off by ~ U(0.01, 0.03) m in a
direction uniform on the sphere, and the drawer's pull direction tilted by ~ U(0°, 10°) about a
uniformly random axis normal to it. The target opening L ~ U(0.20, 0.30) m is the instruction
("open the drawer about 25 cm").

Contract (the commander, scripted)
----------------------------------
Stage 1, **pull**: the right hand on a line to the detected grip point plus L along the detected
pull direction (pelvis frame, an absolute target: the handle error moves the line's end, up to
3 cm along and across), at a mean 0.10 m/s (minimum-jerk; a deliberate pull), the palm's
orientation held. Specs: the tangent ``tracking`` [gain, reference] (the reference may wait while
the drawer sticks); the tangent's normal subspace ``compliant`` [gain] (a wrong direction must not
load the runners and the grasp). Timeout max(10 s, 3 × the nominal duration).

Revisions (:meth:`DrawerInstance.revise`, the paper's Verifier/Analyzer from fresh observations):
after a stage has ended (and 0.5 s), if the drawer's measured opening is more than 1 cm short of
L, a line by the measured remainder along the same detected direction, from where the hand is;
at most 3 revisions; none once open, or after the grasp was lost.

Status
------
Four stages: grasped (the weld active at the start), broke away (the drawer 2 cm open while the
grasp held), half open (L/2), opened (within :data:`OPEN_TOL_M` = 1 cm of L, or beyond, with the
grasp held). progress = stages / 4. Success = opened with the grasp held (at that instant).
Failed = the grasp lost, the robot fell (pelvis below 0.55 m or tilted more than 0.6 rad), the
simulation diverged. Trial limit ``duration_s`` = 30 s of simulated time (from the first stage).

Metrics: ``opening_m`` (now), ``max_opening_m`` (the furthest while the grasp held),
``target_opening_m``, ``peak_lateral_force_n`` (the largest force of the hand on the handle
across the drawer's true axis, 500 Hz samples, while the grasp held), ``lateral_force_n``,
``pull_force_n`` / ``peak_pull_force_n`` (along the axis, outward positive), ``grasp_losses``
(0 or 1: a loss ends the trial), ``grasp_attached``, ``breakaway_force_n`` (F_s),
``friction_force_n`` (the limit now), ``drawer_speed_m_s``, ``grip_roll_rad`` (the hand's turn
about the bar), ``revisions``, ``stages_completed``, ``pelvis_height_m``.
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
from kpid.sim.tasks.params import ParamTable, uniform

SCENE_PATH: Path = models_dir() / "scenes" / "drawer.xml"
HAND = "right"

# -- geometry (pelvis frame of the stance) ---------------------------------------------------------
GRASP_PELVIS_M = (0.35, -0.20, 0.10)  # the palm point on the closed drawer's handle
PULL_DIR_PELVIS = (-1.0, 0.0, 0.0)  # the drawer opens toward the robot
BAR_AXIS_PELVIS = (0.0, 1.0, 0.0)  # the bar runs across the drawer (either sense)
GRIP_FROM_BAR_M = (0.06, 0.0, 0.051)  # the grip site from the bar's axis, cabinet frame (x toward the robot)
TRAVEL_M = 0.40
DRAWER_BOX_M = (0.40, 0.44, 0.16)  # depth, width, height of the moving drawer (for its inertia)
PALM_PLACEMENT_TOL_M = 0.02

# -- the drawer and its runners ----------------------------------------------------------------------
MASS_RANGE_KG = (2.0, 5.0)
STATIC_FRICTION_RANGE = (0.20, 0.40)
DYNAMIC_RATIO_RANGE = (0.5, 0.8)
STRIBECK_SPEED_M_S = 0.005
VISCOUS_NS_M = 1.0

# -- the task and the detector -------------------------------------------------------------------------
TARGET_RANGE_M = (0.20, 0.30)
DIRECTION_ERROR_MAX_RAD = math.radians(10.0)
HANDLE_ERROR_RANGE_M = (0.01, 0.03)

# -- grasp ---------------------------------------------------------------------------------------------
GRASP_BREAK_ALONG_N = 30.0
GRASP_BREAK_ACROSS_N = 80.0
GRASP_BREAK_TWIST_NM = 4.0  # about an axis across the bar
GRIP_ROLL_FRICTION_NM = 0.2  # the hook turning about the bar (scene: drawer_grip_roll's frictionloss)
GRIP_ROLL_OFF_RAD = 0.6  # the hand turned this far about the bar has rolled off it
GRASP_BREAK_HOLD_S = 0.010

# -- contract and trial ----------------------------------------------------------------------------------
PULL_SPEED_M_S = 0.10
MIN_TIMEOUT_S = 10.0
MAX_REVISIONS = 3
OPEN_TOL_M = 0.01
BREAKAWAY_M = 0.02
DURATION_S = 30.0
N_STAGES = 4

# -- failure -----------------------------------------------------------------------------------------
PELVIS_MIN_HEIGHT_M = 0.55
PELVIS_MAX_TILT_RAD = 0.6

_TWO_PI = 2.0 * math.pi


#: The drawer's trial parameters, in draw order; the published ranges are the module constants.
PARAMS = ParamTable("drawer", (
    uniform("target_opening_m", "m", TARGET_RANGE_M, "how far to open the drawer (the instruction)",
            bounds=(0.01, TRAVEL_M)),
    uniform("drawer_mass_kg", "kg", MASS_RANGE_KG, "moving mass: drawer box with its contents", bounds=(0.1, None)),
    uniform("static_friction", "1", STATIC_FRICTION_RANGE, "runners' static coefficient μ_s (breakaway F_s = μ_s m g)",
            bounds=(0.0, 2.0)),
    uniform("dynamic_ratio", "1", DYNAMIC_RATIO_RANGE, "sliding over breakaway friction F_k / F_s", bounds=(0.0, 1.0)),
    uniform("direction_error_rad", "rad", (0.0, DIRECTION_ERROR_MAX_RAD), "detector's pull-direction error (10° at most)",
            bounds=(0.0, 0.5 * math.pi)),
    uniform("direction_error_dir_rad", "rad", (0.0, _TWO_PI), "axis of that tilt, about the pull direction (0: the bar's axis)"),
    uniform("handle_error_m", "m", HANDLE_ERROR_RANGE_M, "detector's grip-point error", bounds=(0.0, 0.2)),
    uniform("handle_error_azimuth_rad", "rad", (0.0, _TWO_PI), "its direction: azimuth (pelvis frame)"),
    uniform("handle_error_up", "1", (-1.0, 1.0), "its direction: sine of the elevation", bounds=(-1.0, 1.0)),
))


@dataclass(frozen=True)
class DrawerParams:
    """The randomised parameters of one trial (:data:`PARAMS`; ranges in the module docstring)."""

    seed: int
    target_opening_m: float
    drawer_mass_kg: float
    static_friction: float
    dynamic_ratio: float
    direction_error_rad: float
    direction_error_dir_rad: float
    handle_error_m: float
    handle_error_azimuth_rad: float
    handle_error_up: float

    @classmethod
    def draw(cls, seed: int, overrides: Mapping | None = None) -> "DrawerParams":
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x445241574552]))  # "DRAWER"
        return cls(seed=int(seed), **PARAMS.draw(rng, overrides))

    @property
    def breakaway_force_n(self) -> float:
        """F_s = μ_s m g [N] (standard gravity)."""
        return self.static_friction * self.drawer_mass_kg * 9.81

    @property
    def sliding_force_n(self) -> float:
        """F_k = r F_s [N]."""
        return self.dynamic_ratio * self.breakaway_force_n

    def handle_error(self) -> np.ndarray:
        """(3,) the detector's grip-point error [m, pelvis frame]."""
        up = self.handle_error_up
        c = math.sqrt(max(0.0, 1.0 - up * up))
        az = self.handle_error_azimuth_rad
        return self.handle_error_m * np.array([c * math.cos(az), c * math.sin(az), up])

    def as_dict(self) -> dict:
        d = asdict(self)
        d["breakaway_force_n"] = self.breakaway_force_n
        d["sliding_force_n"] = self.sliding_force_n
        return d


def friction_limit_n(speed_m_s, static_n: float, sliding_n: float, stribeck_m_s: float = STRIBECK_SPEED_M_S):
    """The runners' friction limit [N] at drawer speed ``speed_m_s`` (Stribeck curve; arrays broadcast)."""
    x = np.asarray(speed_m_s, dtype=float) / stribeck_m_s
    return sliding_n + (static_n - sliding_n) * np.exp(-x * x)


@lru_cache(maxsize=1)
def _robot_model():
    from kpid.robot_model import RobotModel

    return RobotModel.load()


def stance_q_motor() -> np.ndarray:
    """(29,) the backend's default stance (default SimParams) with its default arms."""
    from kpid.backend.params import SimParams
    from kpid.backend.tracker import stance_q_motor as _stance

    return _stance(SimParams())


def grip_rot_pelvis() -> np.ndarray:
    """(3,3) the grasp's palm orientation (palm → pelvis): fingers forward (x), palm facing down (y = −z)."""
    return np.column_stack([(1.0, 0.0, 0.0), (0.0, 0.0, -1.0), (0.0, 1.0, 0.0)])


def grip_reach(rm=None):
    """The right hand's :class:`kpid.sim.reach.GripReach` for the grasp: the bar along the palm's z axis."""
    from kpid.sim.reach import GripReach

    return GripReach(rm if rm is not None else _robot_model(), HAND, stance_q_motor(), grip_axis_palm=(0.0, 0.0, 1.0))


@lru_cache(maxsize=1)
def _grasp_arm() -> tuple[float, ...]:
    sol = grip_reach().grip(np.asarray(GRASP_PELVIS_M), np.asarray(BAR_AXIS_PELVIS), spins=[0.0])
    if not sol.reached:
        raise TaskError("no arm posture reaches the drawer's handle", sol.pos_error_m)
    return tuple(float(x) for x in sol.q_arm)


def _quat_of_mat(rot: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(rot, dtype=float).reshape(9))
    return q


def _rot_about(axis, angle: float) -> np.ndarray:
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)


def _rotz(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class _Ids:
    """Indices of the scene's named elements in a composed model."""

    def __init__(self, m):
        def get(kind, name):
            i = mujoco.mj_name2id(m, kind, name)
            if i < 0:
                raise TaskError("the model lacks a drawer scene element (build the backend with scene=DrawerInstance.scene_path)",
                                name)
            return i

        B, J, S = mujoco.mjtObj.mjOBJ_BODY, mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_SITE
        self.cabinet = get(B, "drawer_cabinet")
        self.drawer = get(B, "drawer")
        j = get(J, "drawer_slide")
        self.slide_q, self.slide_v = int(m.jnt_qposadr[j]), int(m.jnt_dofadr[j])
        self.grip = get(S, "drawer_grip")
        self.grip_body = get(B, "drawer_handle_grip")
        r = get(J, "drawer_grip_roll")
        self.roll_q, self.roll_v = int(m.jnt_qposadr[r]), int(m.jnt_dofadr[r])
        self.palm = get(S, "right_palm")
        self.grasp = get(mujoco.mjtObj.mjOBJ_EQUALITY, "drawer_grasp")


class DrawerInstance:
    """One drawer trial (see the module docstring). Built by :meth:`DrawerTask.instance`."""

    scene_path: Path = SCENE_PATH
    duration_s: float = DURATION_S
    name = "drawer"

    def __init__(self, p: DrawerParams):
        self.p = p
        self.params = p.as_dict()
        self._ids: _Ids | None = None
        self._fs = p.breakaway_force_n
        self._fk = p.sliding_force_n
        self._reset_record()

    def _reset_record(self) -> None:
        self._attached_at_start = False
        self._attached = False
        self._over_since: float | None = None
        self._lost = ""
        self._max_open = 0.0
        self._broke_away = self._half = False
        self._success_t: float | None = None
        self._wrench = np.zeros(6)
        self._lateral = self._pull = 0.0
        self._peak_lateral = self._peak_pull = 0.0
        self._revisions = 0
        self._friction = self._fs

    # -- set-up ------------------------------------------------------------------------------------
    def initial_q_motor(self) -> np.ndarray:
        """(29,) stance legs and waist, default left arm, right palm on the closed drawer's grip (palm down)."""
        q = stance_q_motor()
        q[_robot_model().arm_motor_idx[HAND]] = _grasp_arm()
        return q

    def setup(self, backend, grasp: bool = True) -> None:
        """Randomise the drawer, place the cabinet so its grip site sits at the robot's actual right
        palm and (``grasp``) activate the grasp weld. Call after ``backend.reset(q_motor_init=initial_q_motor())``."""
        m, d = backend.mj_model, backend.mj_data
        ids = self._ids = _Ids(m)
        p = self.p
        mujoco.mj_kinematics(m, d)
        pel = backend.root_body
        self._pelvis_pos = d.xpos[pel].copy()
        self._pelvis_rot = d.xmat[pel].reshape(3, 3).copy()
        palm_w = d.site_xpos[ids.palm].copy()
        palm_rot = d.site_xmat[ids.palm].reshape(3, 3).copy()
        palm_pel = self._pelvis_rot.T @ (palm_w - self._pelvis_pos)
        off = float(np.linalg.norm(palm_pel - np.asarray(GRASP_PELVIS_M)))
        if off > PALM_PLACEMENT_TOL_M:
            raise TaskError("the right palm is not at the drawer's grip: reset the backend with initial_q_motor()", round(off, 4))

        # the cabinet: level, facing the robot (its x = the pelvis heading's −x), its grip site on the palm
        yaw = math.atan2(self._pelvis_rot[1, 0], self._pelvis_rot[0, 0])
        Rc = self._cab_rot = _rotz(yaw + math.pi)
        self.axis_world = Rc[:, 0].copy()  # the drawer opens along this (toward the robot)
        self.bar_world = Rc[:, 1].copy()
        m.body_quat[ids.cabinet] = _quat_of_mat(Rc)
        m.body_pos[ids.cabinet] = palm_w - Rc @ np.asarray(GRIP_FROM_BAR_M)
        m.site_pos[ids.grip] = GRIP_FROM_BAR_M
        m.site_quat[ids.grip] = _quat_of_mat(Rc.T @ palm_rot)
        self.bar_closed_world = m.body_pos[ids.cabinet].copy()

        # the drawer's mass (a uniform box) and its runners
        mass = p.drawer_mass_kg
        a, b, c = DRAWER_BOX_M
        m.body_mass[ids.drawer] = mass
        m.body_inertia[ids.drawer] = (mass / 12.0 * (b * b + c * c), mass / 12.0 * (a * a + c * c), mass / 12.0 * (a * a + b * b))
        m.dof_damping[ids.slide_v] = VISCOUS_NS_M
        m.dof_frictionloss[ids.slide_v] = self._fs
        mujoco.mj_setConst(m, mujoco.MjData(m))  # inverse weights for the new mass (scratch data)

        m.dof_frictionloss[ids.roll_v] = GRIP_ROLL_FRICTION_NM
        d.qpos[ids.slide_q] = d.qpos[ids.roll_q] = 0.0
        d.qvel[ids.slide_v] = d.qvel[ids.roll_v] = 0.0
        d.qfrc_applied[ids.slide_v] = 0.0
        self._reset_record()
        d.eq_active[ids.grasp] = 1 if grasp else 0
        self._attached = self._attached_at_start = bool(grasp)
        mujoco.mj_forward(m, d)
        self.grasp_pelvis = palm_pel  # the true grip point at the start, pelvis frame

    def _need_setup(self) -> _Ids:
        if self._ids is None:
            raise TaskError("call setup(backend) first")
        return self._ids

    # -- geometry ------------------------------------------------------------------------------------
    def opening(self, backend) -> float:
        """How far the drawer is open [m] (0 closed)."""
        return float(backend.mj_data.qpos[self._need_setup().slide_q])

    def true_direction(self) -> np.ndarray:
        """(3,) the drawer's pull direction, pelvis frame at setup."""
        self._need_setup()
        return self._pelvis_rot.T @ self.axis_world

    def estimated_direction(self) -> np.ndarray:
        """(3,) the detector's pull direction (pelvis frame): the true one tilted by this trial's error."""
        p = self.p
        d = self.true_direction()
        e1 = self._pelvis_rot.T @ self.bar_world
        e1 = e1 - d * (d @ e1)
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(d, e1)
        axis = math.cos(p.direction_error_dir_rad) * e1 + math.sin(p.direction_error_dir_rad) * e2
        v = _rot_about(axis, p.direction_error_rad) @ d
        return v / np.linalg.norm(v)

    def estimated_grasp(self) -> np.ndarray:
        """(3,) the detector's grip point (where the palm holds the handle), pelvis frame."""
        self._need_setup()
        return self.grasp_pelvis + self.p.handle_error()

    # -- the contract -----------------------------------------------------------------------------------
    def contract(self, backend=None):  # noqa: ARG002 - the detector's estimates were fixed at setup
        """Stage 1: the pull (a validated :class:`kpid.wire.Contract`)."""
        from kpid.wire import LineMotion

        L = self.p.target_opening_m
        target = self.estimated_grasp() + L * self.estimated_direction()
        motion = LineMotion(frame="pelvis", target_pos_m=tuple(float(x) for x in target), speed_m_s=PULL_SPEED_M_S)
        return self._contract(motion, L, f"drawer-{self.p.seed}-pull")

    def revise(self, backend, t_s: float):  # noqa: ARG002 - time kept for the interface
        """The next stage once a stage has ended short of the target, or None (module docstring)."""
        if self._lost or self._success_t is not None or self._revisions >= MAX_REVISIONS:
            return None
        remaining = self.p.target_opening_m - self.opening(backend)
        if remaining <= OPEN_TOL_M:
            return None
        from kpid.wire import LineMotion

        self._revisions += 1
        off = remaining * self.estimated_direction()
        motion = LineMotion(frame="pelvis", offset_m=tuple(float(x) for x in off), speed_m_s=PULL_SPEED_M_S)
        return self._contract(motion, remaining, f"drawer-{self.p.seed}-r{self._revisions}")

    def _contract(self, motion, length_m: float, contract_id: str):
        from kpid.wire import Contract, HandMotions, Spec, TangentDirection, TangentNormalDirection, check_contract

        specs = [
            Spec(name="pull", hand=HAND, direction=TangentDirection(), requirement="tracking", channels=["gain", "reference"]),
            Spec(name="across", hand=HAND, direction=TangentNormalDirection(), requirement="compliant", channels=["gain"]),
        ]
        nominal = length_m / PULL_SPEED_M_S
        desc = (f"Pull the drawer open by {100 * length_m:.1f} cm with the right hand, which holds its bar pull: track along "
                f"the pull and let the reference wait while the drawer sticks, stay soft across it so that a pull slightly "
                f"off the drawer's runners does not load them or the grip.")
        c = Contract(id=contract_id, description=desc, motions=HandMotions(right=motion), specs=specs,
                     duration_s=None, timeout_s=max(MIN_TIMEOUT_S, 3.0 * nominal))
        return check_contract(c)

    # -- per tick -----------------------------------------------------------------------------------------
    def update(self, backend, t_s: float) -> None:
        """500 Hz: the runners' friction at this speed (stiction), grasp checks, bookkeeping."""
        ids = self._need_setup()
        m, d = backend.mj_model, backend.mj_data
        v = float(d.qvel[ids.slide_v])
        x = v / STRIBECK_SPEED_M_S
        self._friction = self._fk + (self._fs - self._fk) * math.exp(-x * x)
        m.dof_frictionloss[ids.slide_v] = self._friction
        if self._attached:
            self._check_grasp(backend, float(t_s))
        self._count(backend, float(t_s))

    def _count(self, backend, t_s: float) -> None:
        if self._lost or not self._attached:
            return
        x = self.opening(backend)
        self._max_open = max(self._max_open, x)
        if self._max_open >= BREAKAWAY_M:
            self._broke_away = True
        if self._max_open >= 0.5 * self.p.target_opening_m:
            self._half = True
        if self._success_t is None and x >= self.p.target_opening_m - OPEN_TOL_M:
            self._success_t = t_s

    def grip_roll(self, backend) -> float:
        """How far the hand has turned about the bar since the start [rad]."""
        return float(backend.mj_data.qpos[self._need_setup().roll_q])

    def grasp_wrench(self, backend) -> np.ndarray:
        """(6,) the right palm's robot-on-environment wrench through the grasp weld [N, N·m], world
        frame, torque about the palm point (0 when the weld is inactive)."""
        ids = self._need_setup()
        return backend.truth.attachment_wrench(backend.mj_data, (ids.grasp,), ids.palm, np.zeros(6))

    def grasp_loads(self, backend) -> dict:
        """The loads on the grip: forces along and across the bar, torques at the bar's axis about it
        (at most the hook's friction) and across it; the force across the drawer's axis (lateral)
        and along it (pull, outward positive)."""
        ids = self._need_setup()
        d = backend.mj_data
        w = self._wrench = self.grasp_wrench(backend)
        f, tau_palm = w[:3], w[3:]
        bar = d.xpos[ids.grip_body]
        tau = tau_palm + np.cross(d.site_xpos[ids.palm] - bar, f)  # the same wrench about the bar's axis point
        b, a = self.bar_world, self.axis_world
        fb, tb, fa = float(f @ b), float(tau @ b), float(f @ a)
        f2, t2 = float(f @ f), float(tau @ tau)
        return {"along": abs(fb), "across": math.sqrt(max(0.0, f2 - fb * fb)), "roll": abs(tb),
                "twist": math.sqrt(max(0.0, t2 - tb * tb)), "pull": fa, "lateral": math.sqrt(max(0.0, f2 - fa * fa))}

    def _check_grasp(self, backend, t_s: float) -> None:
        ids = self._ids
        if not backend.mj_data.eq_active[ids.grasp]:
            self._attached = False
            if not self._lost:
                self._lost = f"grasp lost: the attachment was released at t={t_s:.3f} s"
            return
        g = self.grasp_loads(backend)
        self._lateral, self._pull = g["lateral"], g["pull"]
        self._peak_lateral = max(self._peak_lateral, g["lateral"])
        self._peak_pull = max(self._peak_pull, g["pull"])
        over = []
        if g["along"] > GRASP_BREAK_ALONG_N:
            over.append(f"force along the bar {g['along']:.1f} N > {GRASP_BREAK_ALONG_N:g} N")
        if g["across"] > GRASP_BREAK_ACROSS_N:
            over.append(f"force across the bar {g['across']:.1f} N > {GRASP_BREAK_ACROSS_N:g} N")
        if g["twist"] > GRASP_BREAK_TWIST_NM:
            over.append(f"torque across the bar {g['twist']:.2f} N·m > {GRASP_BREAK_TWIST_NM:g} N·m")
        roll = self.grip_roll(backend)
        if abs(roll) > GRIP_ROLL_OFF_RAD:  # not a load held for a while: the hand is off the bar
            backend.mj_data.eq_active[ids.grasp] = 0
            self._attached = False
            self._lost = (f"grasp lost at t={t_s:.3f} s: the hand turned {math.degrees(roll):.0f}° about the bar "
                          f"(> {math.degrees(GRIP_ROLL_OFF_RAD):.0f}°) and rolled off it")
            return
        if not over:
            self._over_since = None
            return
        if self._over_since is None:
            self._over_since = t_s
        if t_s - self._over_since >= GRASP_BREAK_HOLD_S - 1e-9:
            backend.mj_data.eq_active[ids.grasp] = 0
            self._attached = False
            self._lost = f"grasp lost at t={t_s:.3f} s: " + "; ".join(over) + f" for {1000 * (t_s - self._over_since):.0f} ms"

    # -- status -----------------------------------------------------------------------------------------
    def status(self, backend, t_s: float) -> TaskStatus:
        ids = self._need_setup()
        d = backend.mj_data
        if self._attached and not d.eq_active[ids.grasp] and not self._lost:
            self._attached = False
            self._lost = f"grasp lost: the attachment was released at t={t_s:.3f} s"
        self._count(backend, float(t_s))
        success = self._success_t is not None
        stages = int(self._attached_at_start) + int(self._broke_away) + int(self._half) + int(success)
        pel = backend.root_body
        pz = float(d.xpos[pel][2])
        tilt = math.acos(max(-1.0, min(1.0, float(d.xmat[pel][8]))))
        reason, failed = "", False
        if success:
            reason = f"opened {100 * self._max_open:.1f} cm (target {100 * self.p.target_opening_m:.1f} cm) at t={self._success_t:.3f} s"
        elif not (np.all(np.isfinite(d.qpos)) and d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number == 0):
            failed, reason = True, "the simulation diverged"
        elif self._lost:
            failed, reason = True, self._lost
        elif pz < PELVIS_MIN_HEIGHT_M or tilt > PELVIS_MAX_TILT_RAD:
            failed, reason = True, f"the robot fell (pelvis at {pz:.2f} m, tilted {tilt:.2f} rad)"
        metrics = {
            "opening_m": self.opening(backend),
            "max_opening_m": self._max_open,
            "target_opening_m": self.p.target_opening_m,
            "peak_lateral_force_n": self._peak_lateral,
            "lateral_force_n": self._lateral,
            "pull_force_n": self._pull,
            "peak_pull_force_n": self._peak_pull,
            "grasp_losses": int(bool(self._lost)),
            "grasp_attached": bool(self._attached),
            "breakaway_force_n": self._fs,
            "friction_force_n": self._friction,
            "drawer_speed_m_s": float(d.qvel[ids.slide_v]),
            "grip_roll_rad": self.grip_roll(backend),
            "revisions": self._revisions,
            "stages_completed": stages,
            "pelvis_height_m": pz,
        }
        return TaskStatus(progress=stages / N_STAGES, success=success, failed=failed, reason=reason, metrics=metrics)


class DrawerTask:
    """The drawer task family: ``instance(seed, overrides)`` draws one trial's parameters."""

    name = "drawer"

    def params(self) -> ParamTable:
        """The trial parameters (:data:`PARAMS`)."""
        return PARAMS

    def instance(self, seed: int, overrides: Mapping | None = None) -> DrawerInstance:
        return DrawerInstance(DrawerParams.draw(trial_seed(seed), overrides))
