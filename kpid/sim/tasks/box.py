"""The bimanual box (paper Sec. "Box Transport and Load Robustness"): scene, randomisation, sensing, commander.

Shared by :mod:`kpid.sim.tasks.box_lift` (the stationary lifting tests at three masses) and
:mod:`kpid.sim.tasks.box_transport` (grasp, lift, turn 180°, squat 10 cm, place on a second
table). Scene: ``kpid/models/scenes/box.xml``.

The paper's setting: a G1 with two three-fingered Dex3 hands lifts an ordinary shipping carton by
pressing its side walls; "our ordinary shipping carton has packing tape on its sides and no
antislip treatment, yielding relatively low-friction contacts"; masses Light 0.85 kg, Medium
1.85 kg, Heavy 3 kg with the load at far, middle and near positions inside; lift 3 s, hold 3 s,
success = the box fully clear of the table for the whole hold; the agent asked for inward force
ranges of 25–40 N (Medium) and 35–50 N (Heavy), or, asked for stiffness values, chose 500 and
600 N/m with the reference 10 cm inside the box (and drove the motors into faults).

Every number below was chosen from that description and the robot's reach before any controller
ran on this scene. Units SI, angles in rad, the pelvis frame of the stance (x forward, y left,
z up; the stance's pelvis is 0.784 m above the floor).

Geometry
--------
- Palms: kpid's G1 hand is a block 13 × 6.7 × 10.6 cm (along the fingers × thickness × height:
  the bounds of the reference model's hand) on the wrist-yaw link; its palm side faces −y of the
  palm frame on the left hand and +y on the right (at zero arm angles the forearms point forward
  and the palms face each other), the palm surface :data:`PALM_SURFACE_M` from the palm point. Grasp: palm
  point on the middle of a side face, fingers forward, palm plate vertical (palm frame = the
  carton's frame, up to the detector's error). ArmIK reaches that pose (residual < 1 mm, every
  joint > 0.2 rad inside its limits) for palm points 0.10–0.17 m to the side and 0.29–0.32 m
  ahead from 0.04 to 0.28 m above the pelvis (0.07–0.31 m at 0.35 m ahead); below 0.04 m it
  does not (28–72 mm residual). With the 15 cm lift and the detector's 3 cm, the carton's
  centre must be 0.07–0.10 m above the pelvis. Hence the ranges below.
- Carton (a rigid box: it does not deform until it crushes): width between the palms
  W ~ U(0.22, 0.30) m, depth D ~ U(0.16, 0.24) m, height H ~ U(0.16, 0.22) m (small shipping
  cartons); shell 0.30 kg (single-wall corrugated board of that size), the rest of the mass a
  compact load (an 8 cm cube) on the carton's floor, at the far (+0.30 D), middle or near
  (−0.30 D) position along x: the centre of mass moves up to 4.7 cm off the grasp line, so the
  palms must also resist a moment. Placement: centre x ~ U(0.28, 0.31) m, y ~ U(−0.02, 0.02) m,
  z ~ U(0.07, 0.10) m above the pelvis, yaw ~ U(−5°, 5°), resting on table A.
- Table A: top 0.60 × 0.80 m, its near edge 0.14 m ahead of the pelvis, its height whatever puts
  the carton's centre there (0.745–0.805 m at the stance's 0.784 m pelvis). Table B (box_transport):
  the same table 0.44 m behind the robot, lower by ~ U(0.04, 0.06) m (after the 10 cm squat the
  carton, lifted 10 cm, is 4–6 cm above it).

Contact and the carton
----------------------
- Palm–carton friction μ ~ U(0.30, 0.50) per trial: corrugated liner board and polypropylene
  packing tape measure static coefficients of about 0.3–0.5 against smooth materials (the range
  of TAPPI T 815/T 816 board tests without a frictionizing finish); the Dex3's fingertip pads are
  not modelled, so the carton's coefficient governs (geom priority). At μ = 0.30 a 3 kg carton
  needs 49 N per palm to hang still, at μ = 0.50 29 N: the paper's heavy band (35–50 N) holds it
  only on the upper part of the range, the light one (0.85 kg: 8–14 N) always.
- Crush: the carton's side wall gives way when a palm presses it harder than F_crush
  ~ U(90, 130) N for 20 ms (a single-wall side panel loaded by a palm buckles at about a hundred
  newtons, far below the box's edge-crush strength; above every band the paper used): the trial
  fails ("crushed").
- The scene's ``impratio`` 10 keeps MuJoCo's soft friction from creeping: at 2–8 % above the
  slip limit a squeezed carton creeps 3–7 mm in 2.5 s (25–45 mm with MuJoCo's default).

The detector
------------
The commander sees each contact face through a detector: its centre off by ~ U(0.01, 0.03) m in
a random direction and its normal tilted by ~ U(0°, 4°), independently per face. Everything the
commander writes comes from those estimates (and, between stages, from fresh observations of the
palms and the carton, as the paper's Verifier has).

Commanders (the contracts, written as the paper's agent wrote them)
-------------------------------------------------------------------
- ``force_range`` (default): per hand an inward force range on the face normal — 25–40 N (light,
  medium), 35–50 N (heavy), the paper's choices (it reports no light one; the medium band is
  used) — as ``constrained`` along the detected inward normal (channel gain), and ``tracking`` in
  the face plane (channel gain). Nothing names a gain.
- ``stiffness`` (the paper's ablation): the same motions, the inward direction ``tracking`` with
  ``stiffness`` 500 N/m (light, medium) or 600 N/m (heavy), the values the paper's agent chose.
Both press the reference 10 cm into the box (the paper's "10 cm reference offset").

Stages (:class:`BoxCommander`): approach (the hands rise beside the body above the table's
top, come forward beside the carton, then the palm points 10 cm outside the detected faces (the
palm surfaces 5.5 cm), palm frames turned to them; 3 s: the paper's Verifier rejected a straight approach that interfered with the tabletop), press (lines to 10 cm inside
the faces in 1.5 s; the contract lasts 2.5 s), then the task's own (lift and hold; or lift,
turn, squat, place, release).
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
from kpid.sim.tasks.base import TaskError
from kpid.sim.tasks.params import ParamTable, choice, uniform

SCENE_PATH: Path = models_dir() / "scenes" / "box.xml"

# -- geometry ------------------------------------------------------------------------------------
BOX_WIDTH_RANGE_M = (0.22, 0.30)
BOX_DEPTH_RANGE_M = (0.16, 0.24)
BOX_HEIGHT_RANGE_M = (0.16, 0.22)
BOX_X_RANGE_M = (0.28, 0.31)
BOX_Z_RANGE_M = (0.07, 0.10)  # the carton's centre above the pelvis
BOX_Y_RANGE_M = (-0.02, 0.02)
BOX_YAW_RANGE_RAD = (math.radians(-5.0), math.radians(5.0))
TABLE_B_DROP_RANGE_M = (0.04, 0.06)
TABLE_CENTRE_X_M = 0.44  # table A ahead, table B behind
TABLE_HALF_X_M, TABLE_HALF_Y_M, TABLE_THICKNESS_M = 0.30, 0.40, 0.03

# -- the carton ------------------------------------------------------------------------------------
MASSES_KG = {"light": 0.85, "medium": 1.85, "heavy": 3.0}
SHELL_MASS_KG = 0.30
LOAD_SIZE_M = 0.08
LOAD_POSITIONS = {"far": 0.30, "middle": 0.0, "near": -0.30}  # fraction of the depth, along +x of the carton
FRICTION_RANGE = (0.30, 0.50)
CRUSH_FORCE_RANGE_N = (90.0, 130.0)
CRUSH_HOLD_S = 0.020

# -- the detector ------------------------------------------------------------------------------------
FACE_ERROR_RANGE_M = (0.01, 0.03)
FACE_TILT_MAX_RAD = math.radians(4.0)

# -- the commander -------------------------------------------------------------------------------------
COMMANDERS = ("force_range", "stiffness")
FORCE_RANGE_N = {"light": (25.0, 40.0), "medium": (25.0, 40.0), "heavy": (35.0, 50.0)}
ABLATION_STIFFNESS_N_M = {"light": 500.0, "medium": 500.0, "heavy": 600.0}
PRESS_DEPTH_M = 0.10
PREGRASP_OUT_M = 0.10  # the palm point this far outside the detected face: its surface 5.5 cm away
PALM_SURFACE_M = 0.045  # the palm surface's distance from the palm point (kpid's G1 hand)
APPROACH_S = 3.0
PRESS_S = 1.5
PRESS_STAGE_S = 2.5

# -- status ------------------------------------------------------------------------------------------
CLEAR_M = 0.002  # "fully clear": every corner at least this far above the table top, no contact
CONTACT_N = 2.0  # a palm touches the carton when its normal force exceeds this
PELVIS_MIN_HEIGHT_M = 0.45
PELVIS_MAX_TILT_RAD = 0.6


def _u(rng: np.random.Generator, lo_hi: tuple[float, float]) -> float:
    return float(rng.uniform(lo_hi[0], lo_hi[1]))


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def _rot_about(axis, angle: float) -> np.ndarray:
    a = _unit(axis)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)


def _rotz(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _quat_of_mat(rot: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(rot, dtype=float).reshape(9))
    return q


def param_table(task: str, mass_default: str | None = None) -> ParamTable:
    """The trial parameters of a box task, in draw order (ranges: the module docstring). The
    detector's error of each face: magnitude, azimuth and the sine of its elevation (a direction
    uniform on the sphere), and the normal's tilt angle and the direction of its axis (in the
    face plane, from the vertical)."""
    rows = [
        choice("mass", tuple(MASSES_KG), "the carton with its load: light 0.85, medium 1.85, heavy 3 kg", default=mass_default),
        choice("load_position", tuple(LOAD_POSITIONS), "the load inside the carton: far (+0.3 D), middle, near (-0.3 D)"),
        choice("commander", COMMANDERS, "who writes the contracts: force ranges, or the ablation's stiffness values",
               default="force_range"),
        uniform("box_width_m", "m", BOX_WIDTH_RANGE_M, "carton width, between the palms", bounds=(0.12, 0.34)),
        uniform("box_depth_m", "m", BOX_DEPTH_RANGE_M, "carton depth, along the robot's heading", bounds=(0.08, 0.30)),
        uniform("box_height_m", "m", BOX_HEIGHT_RANGE_M, "carton height", bounds=(0.12, 0.30)),
        uniform("box_x_m", "m", BOX_X_RANGE_M, "carton centre ahead of the pelvis"),
        uniform("box_y_m", "m", BOX_Y_RANGE_M, "carton centre left of the pelvis"),
        uniform("box_yaw_rad", "rad", BOX_YAW_RANGE_RAD, "carton yaw on the table"),
        uniform("box_z_m", "m", BOX_Z_RANGE_M, "carton centre above the pelvis (sets table A's height)"),
        uniform("table_b_drop_m", "m", TABLE_B_DROP_RANGE_M, "table B lower than table A by this"),
        uniform("friction", "1", FRICTION_RANGE, "palm-carton (and carton-table) friction coefficient", bounds=(0.01, 2.0)),
        uniform("crush_force_n", "N", CRUSH_FORCE_RANGE_N, "a palm pressing harder than this for 20 ms crushes the carton",
                bounds=(1.0, None)),
    ]
    for h in ("left", "right"):
        rows += [
            uniform(f"face_error_{h}_m", "m", FACE_ERROR_RANGE_M, f"detector's error of the {h} face's centre", bounds=(0.0, 0.2)),
            uniform(f"face_error_{h}_azimuth_rad", "rad", (0.0, 2.0 * math.pi), "its direction: azimuth"),
            uniform(f"face_error_{h}_up", "1", (-1.0, 1.0), "its direction: sine of the elevation", bounds=(-1.0, 1.0)),
            uniform(f"face_tilt_{h}_rad", "rad", (0.0, FACE_TILT_MAX_RAD), f"tilt of the detected {h} normal",
                    bounds=(0.0, 0.5 * math.pi)),
            uniform(f"face_tilt_{h}_dir_rad", "rad", (0.0, 2.0 * math.pi), "direction of the tilt's axis in the face plane"),
        ]
    return ParamTable(task, rows)


@dataclass(frozen=True)
class BoxParams:
    """The parameters of one trial (:func:`param_table`; ranges in the module docstring)."""

    seed: int
    mass: str  # light | medium | heavy
    load_position: str  # far | middle | near
    commander: str  # force_range | stiffness
    box_width_m: float
    box_depth_m: float
    box_height_m: float
    box_x_m: float
    box_y_m: float
    box_yaw_rad: float
    box_z_m: float
    table_b_drop_m: float
    friction: float
    crush_force_n: float
    face_error_left_m: float
    face_error_left_azimuth_rad: float
    face_error_left_up: float
    face_tilt_left_rad: float
    face_tilt_left_dir_rad: float
    face_error_right_m: float
    face_error_right_azimuth_rad: float
    face_error_right_up: float
    face_tilt_right_rad: float
    face_tilt_right_dir_rad: float

    @classmethod
    def draw(cls, seed: int, table: ParamTable | None = None, overrides: Mapping | None = None) -> "BoxParams":
        """This seed's parameters (``table`` in its order, :data:`LIFT_PARAMS` by default),
        ``overrides`` applied (``{"mass": "heavy"}``, ``{"friction": "0.3:0.35"}``, ...)."""
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x424F58]))  # "BOX"
        return cls(seed=int(seed), **(table or LIFT_PARAMS).draw(rng, overrides))

    @property
    def mass_kg(self) -> float:
        return MASSES_KG[self.mass]

    def face_error(self, hand: str) -> np.ndarray:
        """(3,) the detector's error of a face's centre [m, pelvis frame]."""
        r = getattr(self, f"face_error_{hand}_m")
        az = getattr(self, f"face_error_{hand}_azimuth_rad")
        up = getattr(self, f"face_error_{hand}_up")
        c = math.sqrt(max(0.0, 1.0 - up * up))
        return r * np.array([c * math.cos(az), c * math.sin(az), up])

    def face_tilt(self, hand: str, normal: np.ndarray) -> np.ndarray:
        """(3,3) the rotation that tilts a face's true ``normal`` into the detected one."""
        ang = getattr(self, f"face_tilt_{hand}_rad")
        d = getattr(self, f"face_tilt_{hand}_dir_rad")
        n = _unit(normal)
        e1 = np.array([0.0, 0.0, 1.0]) - n * n[2]
        e1 = _unit(e1) if np.linalg.norm(e1) > 1e-9 else _unit(np.cross(n, [1.0, 0.0, 0.0]))
        e2 = np.cross(n, e1)
        return _rot_about(math.cos(d) * e1 + math.sin(d) * e2, ang)

    def as_dict(self) -> dict:
        d = asdict(self)
        d["mass_kg"] = self.mass_kg
        return d


#: box_lift's parameters (the mass drawn among the three); box_transport's (light unless overridden)
LIFT_PARAMS = param_table("box_lift")
TRANSPORT_PARAMS = param_table("box_transport", mass_default="light")


def carton_inertia(p: BoxParams) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """(mass, centre of mass (3,), inertia about it (3,3), the load's centre (3,)) of shell + load,
    carton frame."""
    D, W, H = p.box_depth_m, p.box_width_m, p.box_height_m
    ms, M = SHELL_MASS_KG, p.mass_kg
    ml = M - ms
    # thin-walled box shell: each face a plate, mass by area
    faces = [((D, W), (0.0, 0.0, 0.5 * H)), ((D, W), (0.0, 0.0, -0.5 * H)),
             ((D, H), (0.0, 0.5 * W, 0.0)), ((D, H), (0.0, -0.5 * W, 0.0)),
             ((W, H), (0.5 * D, 0.0, 0.0)), ((W, H), (-0.5 * D, 0.0, 0.0))]
    area = 2.0 * (D * W + D * H + W * H)
    Is = np.zeros((3, 3))
    for (a, b), c in faces:
        mf = ms * a * b / area
        c = np.asarray(c)
        # plate inertia about its own centre, by its orientation
        if c[2] != 0.0:
            Ip = np.diag([mf * b * b / 12.0, mf * a * a / 12.0, mf * (a * a + b * b) / 12.0])
        elif c[1] != 0.0:
            Ip = np.diag([mf * b * b / 12.0, mf * (a * a + b * b) / 12.0, mf * a * a / 12.0])
        else:
            Ip = np.diag([mf * (a * a + b * b) / 12.0, mf * b * b / 12.0, mf * a * a / 12.0])
        Is += Ip + mf * (c @ c * np.eye(3) - np.outer(c, c))
    pl = np.array([LOAD_POSITIONS[p.load_position] * D, 0.0, -0.5 * H + 0.5 * LOAD_SIZE_M])
    s = LOAD_SIZE_M
    Il = np.eye(3) * ml * s * s / 6.0 + ml * (pl @ pl * np.eye(3) - np.outer(pl, pl))
    com = ml * pl / M
    I_origin = Is + Il
    I_com = I_origin - M * (com @ com * np.eye(3) - np.outer(com, com))
    return M, com, I_com, pl


class _Ids:
    def __init__(self, m):
        def get(kind, name):
            i = mujoco.mj_name2id(m, kind, name)
            if i < 0:
                raise TaskError("the model lacks a box scene element (build the backend with the box scene)", name)
            return i

        B, G, J, S = mujoco.mjtObj.mjOBJ_BODY, mujoco.mjtObj.mjOBJ_GEOM, mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_SITE
        self.carton = get(B, "box_carton")
        self.shell = get(G, "box_carton_shell")
        self.load = get(G, "box_carton_load")
        j = get(J, "box_carton_free")
        self.free_q, self.free_v = int(m.jnt_qposadr[j]), int(m.jnt_dofadr[j])
        self.table = {k: get(B, f"box_table_{k}") for k in ("a", "b")}
        self.top = {k: get(G, f"box_table_{k}_top") for k in ("a", "b")}
        self.legs = {k: [get(G, f"box_table_{k}_leg{i}") for i in range(4)] for k in ("a", "b")}
        self.palm = {h: get(S, f"{h}_palm") for h in ("left", "right")}
        hand_geom = {}
        for h in ("left", "right"):
            body = int(m.site_bodyid[self.palm[h]])
            hand_geom[h] = np.flatnonzero(m.geom_bodyid == body)
        self.hand_geom = hand_geom
        self.geom_hand = np.full(m.ngeom, -1, dtype=int)
        for i, h in enumerate(("left", "right")):
            self.geom_hand[hand_geom[h]] = i


def _set_box_geom(m, g: int, half: np.ndarray) -> None:
    """Resize a compiled box geom (its bounding radius and box too: collision culling uses them)."""
    m.geom_size[g] = half
    m.geom_rbound[g] = float(np.linalg.norm(half))
    m.geom_aabb[g] = (0.0, 0.0, 0.0, *half)


@lru_cache(maxsize=1)
def _stance() -> np.ndarray:
    from kpid.backend.params import SimParams
    from kpid.backend.tracker import stance_q_motor

    return stance_q_motor(SimParams())


class Faces:
    """The carton's two contact faces in the pelvis frame: centres and inward normals per hand."""

    def __init__(self, centre: dict[str, np.ndarray], normal: dict[str, np.ndarray]):
        self.centre, self.normal = centre, normal


class BoxScene:
    """One trial's scene: set-up, sensing and the state the status reads (500 Hz ``update``)."""

    scene_path: Path = SCENE_PATH

    def __init__(self, p: BoxParams):
        self.p = p
        self.params = p.as_dict()
        self._ids: _Ids | None = None
        self._reset_record()

    def _reset_record(self) -> None:
        self._c6 = np.zeros(6)
        self.force = np.zeros(2)  # per hand (left, right): the palm's normal force on the carton [N]
        self._over_since: float | None = None
        self.crushed = ""
        self.on = {"a": False, "b": False, "floor": False}
        self.max_force = np.zeros(2)

    # -- set-up ------------------------------------------------------------------------------------
    def initial_q_motor(self) -> np.ndarray:
        """(29,) the stance with its default arms (hands beside the thighs)."""
        return _stance().copy()

    def setup(self, backend) -> None:
        """Place the tables and the carton for this trial, relative to the robot's actual pelvis."""
        m, d = backend.mj_model, backend.mj_data
        ids = self._ids = _Ids(m)
        p = self.p
        mujoco.mj_kinematics(m, d)
        pel = backend.root_body
        self.pelvis_pos = d.xpos[pel].copy()
        R_pel = d.xmat[pel].reshape(3, 3)
        self.yaw0 = math.atan2(R_pel[1, 0], R_pel[0, 0])
        Rw = self.R_world = _rotz(self.yaw0)  # the stance frame: level, along the pelvis heading
        base = np.array([self.pelvis_pos[0], self.pelvis_pos[1], 0.0])

        h_a = self.pelvis_pos[2] + p.box_z_m - 0.5 * p.box_height_m
        heights = {"a": h_a, "b": h_a - p.table_b_drop_m}
        self.table_top = heights
        for k, sx in (("a", 1.0), ("b", -1.0)):
            m.body_pos[ids.table[k]] = base + Rw @ np.array([sx * TABLE_CENTRE_X_M, 0.0, 0.0])
            m.body_quat[ids.table[k]] = _quat_of_mat(Rw)
            top = ids.top[k]
            _set_box_geom(m, top, np.array([TABLE_HALF_X_M, TABLE_HALF_Y_M, 0.5 * TABLE_THICKNESS_M]))
            m.geom_pos[top] = (0.0, 0.0, heights[k] - 0.5 * TABLE_THICKNESS_M)
            leg_h = 0.5 * (heights[k] - TABLE_THICKNESS_M)
            for i, g in enumerate(ids.legs[k]):
                m.geom_size[g] = (0.02, 0.02, leg_h)
                m.geom_pos[g] = (0.27 * (1 if i < 2 else -1), 0.37 * (1 if i % 2 == 0 else -1), leg_h)
        # the carton
        half = np.array([0.5 * p.box_depth_m, 0.5 * p.box_width_m, 0.5 * p.box_height_m])
        _set_box_geom(m, ids.shell, half)
        m.geom_friction[ids.shell, 0] = p.friction
        mass, com, I, pl = carton_inertia(p)
        w, V = np.linalg.eigh(I)
        if np.linalg.det(V) < 0:
            V[:, 0] = -V[:, 0]
        m.body_mass[ids.carton] = mass
        m.body_ipos[ids.carton] = com
        m.body_iquat[ids.carton] = _quat_of_mat(V)
        m.body_inertia[ids.carton] = w
        m.geom_pos[ids.load] = pl
        m.geom_size[ids.load] = (0.5 * LOAD_SIZE_M,) * 3
        R_box = Rw @ _rotz(p.box_yaw_rad)
        centre_pel = np.array([p.box_x_m, p.box_y_m, p.box_z_m])
        pos = self.pelvis_pos + Rw @ centre_pel
        d.qpos[ids.free_q:ids.free_q + 3] = pos
        d.qpos[ids.free_q + 3:ids.free_q + 7] = _quat_of_mat(R_box)
        d.qvel[ids.free_v:ids.free_v + 6] = 0.0
        m.body_pos[ids.carton] = pos
        m.body_quat[ids.carton] = _quat_of_mat(R_box)
        mujoco.mj_setConst(m, mujoco.MjData(m))  # inverse weights for the new masses (scratch data)
        self._reset_record()
        mujoco.mj_forward(m, d)
        self.half = half
        self.carton_start = pos.copy()

    def _need(self) -> _Ids:
        if self._ids is None:
            raise TaskError("call setup(backend) first")
        return self._ids

    # -- geometry ----------------------------------------------------------------------------------
    def carton_pose(self, backend) -> tuple[np.ndarray, np.ndarray]:
        """(position (3,), rotation (3,3)) of the carton's centre, world frame."""
        ids = self._need()
        d = backend.mj_data
        return d.xpos[ids.carton].copy(), d.xmat[ids.carton].reshape(3, 3).copy()

    def corners_z(self, backend) -> np.ndarray:
        """(8,) heights of the carton's corners [m, world]."""
        pos, R = self.carton_pose(backend)
        s = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float) * self.half
        return pos[2] + s @ R[2]

    def clearance(self, backend, table: str) -> float:
        """Lowest corner's height above ``table``'s top [m] (negative: below it)."""
        return float(self.corners_z(backend).min() - self.table_top[table])

    def true_faces(self, backend, pelvis_frame: bool = True) -> Faces:
        """The carton's faces now (left face at +y of the carton, its inward normal −y)."""
        pos, R = self.carton_pose(backend)
        c = {"left": pos + R @ np.array([0.0, self.half[1], 0.0]), "right": pos + R @ np.array([0.0, -self.half[1], 0.0])}
        n = {"left": -R[:, 1], "right": R[:, 1].copy()}
        if pelvis_frame:
            Rp, pp = self.pelvis_frame(backend)
            c = {h: Rp.T @ (v - pp) for h, v in c.items()}
            n = {h: Rp.T @ v for h, v in n.items()}
        return Faces(c, n)

    def detected_faces(self, backend) -> Faces:
        """What the detector reports: the true faces (pelvis frame) with this trial's errors."""
        f = self.true_faces(backend)
        p = self.p
        c = {h: f.centre[h] + p.face_error(h) for h in ("left", "right")}
        n = {h: _unit(p.face_tilt(h, f.normal[h]) @ f.normal[h]) for h in ("left", "right")}
        return Faces(c, n)

    def pelvis_frame(self, backend) -> tuple[np.ndarray, np.ndarray]:
        """(R, p) of the pelvis (world), as the kernel's contracts read the ``pelvis`` frame."""
        d = backend.mj_data
        pel = backend.root_body
        return d.xmat[pel].reshape(3, 3).copy(), d.xpos[pel].copy()

    def palm_pos(self, backend, hand: str) -> np.ndarray:
        ids = self._need()
        return backend.mj_data.site_xpos[ids.palm[hand]].copy()

    # -- per tick -----------------------------------------------------------------------------------
    def update(self, backend, t_s: float) -> None:
        """500 Hz: the palms' normal forces on the carton, the carton's supports, the crush check."""
        ids = self._need()
        m, d = backend.mj_model, backend.mj_data
        force = self.force
        force[:] = 0.0
        on = self.on
        on["a"] = on["b"] = on["floor"] = False
        shell, gh = ids.shell, ids.geom_hand
        top_a, top_b = ids.top["a"], ids.top["b"]
        c6 = self._c6
        ncon = d.ncon
        if ncon == 0:
            return self._crush_check(t_s)
        geoms = d.contact.geom[:ncon]
        mine = np.flatnonzero(((geoms[:, 0] == shell) | (geoms[:, 1] == shell)) & (d.contact.efc_address[:ncon] >= 0))
        for i in mine:
            g1, g2 = int(geoms[i, 0]), int(geoms[i, 1])
            other = g2 if g1 == shell else g1
            if other == top_a:
                on["a"] = True
            elif other == top_b:
                on["b"] = True
            elif gh[other] >= 0:
                mujoco.mj_contactForce(m, d, int(i), c6)
                force[gh[other]] += c6[0]
            elif m.geom_bodyid[other] == 0:
                on["floor"] = True
        self._crush_check(t_s)

    def _crush_check(self, t_s: float) -> None:
        force = self.force
        np.maximum(self.max_force, force, out=self.max_force)
        if not self.crushed:
            f = float(force.max())
            if f > self.p.crush_force_n:
                if self._over_since is None:
                    self._over_since = t_s
                elif t_s - self._over_since >= CRUSH_HOLD_S - 1e-9:
                    h = "left" if force[0] >= force[1] else "right"
                    self.crushed = (f"the carton was crushed at t={t_s:.3f} s: the {h} palm pressed {f:.0f} N "
                                    f"> {self.p.crush_force_n:.0f} N for {1e3 * (t_s - self._over_since):.0f} ms")
            else:
                self._over_since = None

    def robot_fell(self, backend) -> str:
        d = backend.mj_data
        pel = backend.root_body
        pz = float(d.xpos[pel][2])
        tilt = math.acos(max(-1.0, min(1.0, float(d.xmat[pel][8]))))
        if pz < PELVIS_MIN_HEIGHT_M or tilt > PELVIS_MAX_TILT_RAD:
            return f"the robot fell (pelvis at {pz:.2f} m, tilted {tilt:.2f} rad)"
        return ""

    def diverged(self, backend) -> bool:
        d = backend.mj_data
        return not (np.all(np.isfinite(d.qpos)) and d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number == 0)

    def held(self) -> bool:
        """Both palms press the carton."""
        return bool(self.force.min() > CONTACT_N)


class BoxCommander:
    """The scripted agent's contracts (module docstring, "Commanders" and "Stages"): every motion in
    the pelvis frame, from the detector's faces and fresh observations."""

    def __init__(self, scene: BoxScene, name: str):
        self.scene = scene
        self.p = scene.p
        self.name = name  # the contract id prefix
        self.faces: Faces | None = None

    @staticmethod
    def palm_rot(hand: str, inward: np.ndarray) -> np.ndarray:
        """Palm orientation facing a face with inward normal ``inward``: palm y along −inward (left)
        or +inward (right), fingers forward and level as far as the normal allows."""
        y = -inward if hand == "left" else inward
        y = _unit(y)
        x = np.array([1.0, 0.0, 0.0]) - y * y[0]
        x = _unit(x)
        return np.column_stack([x, y, np.cross(x, y)])

    def _quat(self, hand: str) -> tuple[float, ...]:
        from kpid.kernel.so3 import matrix_to_quat_wxyz

        return tuple(float(v) for v in matrix_to_quat_wxyz(self.palm_rot(hand, self.faces.normal[hand])))

    def squeeze_specs(self) -> list:
        """The inward spec per hand (the commander's kind) and tracking in the face plane."""
        from kpid.wire import AxisDirection, PlaneTangentDirection, Spec

        p = self.p
        out = []
        for h in ("left", "right"):
            n = tuple(float(v) for v in self.faces.normal[h])
            if p.commander == "force_range":
                out.append(Spec(name=f"{h}_squeeze", hand=h, direction=AxisDirection(axis=n, frame="pelvis"),
                                requirement="constrained", force_range=FORCE_RANGE_N[p.mass], channels=["gain"]))
            else:
                out.append(Spec(name=f"{h}_squeeze", hand=h, direction=AxisDirection(axis=n, frame="pelvis"),
                                requirement="tracking", channels=["gain"], stiffness=ABLATION_STIFFNESS_N_M[p.mass]))
            out.append(Spec(name=f"{h}_carry", hand=h, direction=PlaneTangentDirection(normal=n, frame="pelvis"),
                            requirement="tracking", channels=["gain"]))
        return out

    def _contract(self, stage: str, motions: dict, specs: list, duration_s: float | None, desc: str):
        from kpid.wire import Contract, HandMotions, check_contract

        c = Contract(id=f"{self.name}-{self.p.seed}-{stage}", description=desc, motions=HandMotions(**motions),
                     specs=specs, duration_s=duration_s, timeout_s=max(10.0, 3.0 * (duration_s or 5.0)))
        return check_contract(c)

    def approach(self, backend):
        """Stage 1: the hands rise beside the body, come forward beside the carton, then the palm points
    go :data:`PREGRASP_OUT_M` outside the detected faces."""
        from kpid.wire import Waypoint, WaypointsMotion

        self.faces = f = self.scene.detected_faces(backend)
        motions = {}
        for h in ("left", "right"):
            c, n = f.centre[h], f.normal[h]
            pre = c - PREGRASP_OUT_M * n
            side = pre - 0.06 * n
            above = float(pre[2] + 0.05)  # clear of the table's top, whatever the hand's orientation
            wps = [((0.0, float(side[1]), above), 0.4), ((float(pre[0]) - 0.08, float(side[1]), above), 0.75),
                   (tuple(float(v) for v in pre), 1.0)]
            motions[h] = WaypointsMotion(frame="pelvis", waypoints=[
                Waypoint(pos_m=p, quat_wxyz=self._quat(h), time_s=frac * APPROACH_S) for p, frac in wps])
        return self._contract("approach", motions, [], None,
                              "Raise both hands beside the body above the table's top, bring them forward beside the "
                              "carton, then the palms 10 cm outside its side faces, turned to face them.")

    def press(self, backend):  # noqa: ARG002 - the faces were detected at the approach
        """Stage 2: lines to 10 cm inside the detected faces; the inward specs hold the squeeze."""
        from kpid.wire import LineMotion

        f = self.faces
        motions = {h: LineMotion(frame="pelvis", target_pos_m=tuple(float(v) for v in f.centre[h] + PRESS_DEPTH_M * f.normal[h]),
                                 target_quat_wxyz=self._quat(h), duration_s=PRESS_S) for h in ("left", "right")}
        return self._contract("press", motions, self.squeeze_specs(), PRESS_STAGE_S,
                              self._desc("Press both palms onto the carton's side faces"))

    def lines(self, stage: str, offset_m, duration_s: float, contract_s: float, desc: str, specs: bool = True):
        """Both hands move by ``offset_m`` (pelvis frame) in ``duration_s``; the contract lasts ``contract_s``."""
        from kpid.wire import LineMotion

        off = tuple(float(v) for v in offset_m)
        motions = {h: LineMotion(frame="pelvis", offset_m=off, duration_s=duration_s) for h in ("left", "right")}
        return self._contract(stage, motions, self.squeeze_specs() if specs else [], contract_s, self._desc(desc))

    def hold(self, stage: str, contract_s: float, desc: str):
        from kpid.wire import HoldMotion

        motions = {h: HoldMotion(frame="pelvis") for h in ("left", "right")}
        return self._contract(stage, motions, self.squeeze_specs(), contract_s, self._desc(desc))

    def release(self, backend, stage: str, out_m: float, up_m: float, duration_s: float):
        """Both palms to ``out_m`` outside the detected faces (along their outward normals, from
        where a fresh observation puts each palm) and ``up_m`` up; no specs.

        The target is outside the *face*, not ``out_m`` from the hand's reference: the press put the
        reference 10 cm inside the detected face (more inside the true one, by the detector's
        error), so a relative move of 8 cm left some controllers' references still inside the
        carton and the palms pressing it (found in box_transport, seed 0, KPI-fixed: 18 N per palm
        after the release, the carton held 1 cm above table B)."""
        from kpid.wire import LineMotion

        f = self.faces
        R, p_pel = self.scene.pelvis_frame(backend)
        motions = {}
        for h in ("left", "right"):
            n = f.normal[h]
            p = R.T @ (self.scene.palm_pos(backend, h) - p_pel)  # the palm, pelvis frame
            target = p + (float((f.centre[h] - p) @ n) - out_m) * n + np.array([0.0, 0.0, up_m])
            motions[h] = LineMotion(frame="pelvis", target_pos_m=tuple(float(v) for v in target), duration_s=duration_s)
        return self._contract(stage, motions, [], duration_s + 0.5,
                              f"Let go of the carton: palms {100 * out_m:g} cm outside its side faces and {100 * up_m:g} cm up.")

    def _desc(self, what: str) -> str:
        p = self.p
        if p.commander == "force_range":
            lo, hi = FORCE_RANGE_N[p.mass]
            return f"{what}; each palm pushes inward with {lo:g}-{hi:g} N so friction carries the carton, and tracks in the face plane."
        return (f"{what}; the palms are stiff along the face normals ({ABLATION_STIFFNESS_N_M[p.mass]:g} N/m) with the "
                f"reference {100 * PRESS_DEPTH_M:g} cm inside the carton.")
