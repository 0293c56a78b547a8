"""The writing task: write the letters N and B on a whiteboard with a marker held in the right hand.

Issue 11 §3 and the paper's "Board Writing": "Writing requires sustained contact force between the
pen and the whiteboard. Insufficient force causes contact loss, whereas excessive force can impede
the pen's motion." "KPI-fixed and MCC* use the same feedforward force. KPI treats the feedforward
force as an optimization variable, with its contract's force target set to the same value. KPI
and KPI-fixed use zero stiffness along the board normal; the remaining stiffness settings are
matched across KPI, KPI-fixed and MCC*." Its figure: the written strokes of each method beside
the nominal *NB*. Scene: ``kpid/models/scenes/writing.xml``.

Every number below was chosen from that description, a marker's physics and the arm's reach
before any of kpid's controllers ran on this scene; none was tuned on controller outcomes. Units
SI, angles in rad, the pelvis frame of the stance (x forward, y left, z up; the pelvis 0.784 m
above the floor).

The board and the pen
---------------------
- A wall-mounted whiteboard (0.90 × 0.60 m, 15 mm thick), vertical, square to the robot: its
  writing surface faces the robot, its normal into the board is the pelvis's +x. The letters start
  (N's bottom-left) at :data:`LETTERS_ORIGIN_PELVIS_M` = (0.50, −0.05, 0.12) m: 0.90-1.00 m above
  the floor (the robot's chest height), in front of the right shoulder (y −0.05 … −0.215).
- The pen: a bullet-tip whiteboard marker, 13.5 cm long, 17 mm barrel, 15 g, held in the right
  fist along the palm's x axis (the fingers' direction) through the palm point, its tip
  :data:`PEN_TIP_PALM_M` = (0.15, 0, 0) m from the palm point: 6 cm of it stands out of kpid's
  hand block (which ends 9 cm along the fingers), 7.5 cm is inside the fist. A rigid body (a free
  joint) welded to the ``right_palm`` site (``writing_pen_grasp``, activated in ``setup`` with the
  pen's frame on the palm frame; solref 4 ms, solimp 0.95-0.99, torquescale 10: a firm fist, the
  tip gives ~0.1 mm under 1 N across the pen and less under 4 N along it; with MuJoCo's default
  torquescale the light pen turned 3.8° in the grip under 1 N).
  Only the nib's ball (2 mm radius, its front the tip point) touches anything, and only the board.
- Writing posture: the palm's x (the pen) along the board's normal, its z up: the right palm faces
  left, fingers forward, the marker pointing at the board like a held dagger. ArmIK reaches it
  (residual < 0.1 mm, every joint ≥ 0.29 rad inside its limits) over the whole path of both
  letters and the pen-up travel, on the true board and on every detected board of seeds 0-9 and
  the extremes (±3 cm, 3° tilt): measured by ``tests/test_writing_scene.py``. The nearest boards
  (3 cm in front) and their pen-up travel, the palm 0.27 m ahead, are the tightest; 3 cm nearer
  still the margin would be 0.13 rad (the palm 0.24 m ahead), which is why the board is 0.50 m
  away.
- Marker on whiteboard friction μ ~ U(0.15, 0.35) per trial: a felt nib wet with alcohol-based
  ink on a glossy melamine or enamel surface slides easily (the reason whiteboards take markers,
  not pens), with dry coefficients of polymer felts on smooth hard surfaces around 0.2-0.4; MuJoCo
  Coulomb friction, the board's (priority 2). At the band's 4 N the nib drags with 0.6-1.4 N; at
  20 N with 3-7 N, which a 300 N/m in-plane tracking stiffness follows 1-2.3 cm behind: "too
  much force and friction drags the tip".
- Contact: the tip touches the board when the tip–board normal force is > 0 (MuJoCo's contact
  force, summed over the tip's contacts with the board); lifting the pen or the force dropping to
  zero loses it. The contact has MuJoCo's default softness (solref 20 ms, solimp 0.9-0.95): the
  tip sinks ~0.4 mm into the board at 5 N and ~0.6 mm at 10 N (measured with the arm held by joint
  PD), about the give of a felt nib (~10⁴ N/m; reasoned, not measured on a marker); a 4 ms contact
  was nearly rigid (0.01 mm at 6 N).

The letters
-----------
- Capital N and B, 10 cm tall (:data:`LETTER_HEIGHT_M`; the letter height a whiteboard is written
  in to be read across a room), in the board's (u, v) coordinates: u to the right as the robot sees
  the board (the pelvis's −y), v up, the origin at N's bottom-left (:func:`nominal_strokes`).
- N: 7 cm wide, three strokes in one continuous line: up the left stem, the diagonal down to the
  bottom right, up the right stem (how N is written without lifting the pen).
- B: starts 4 cm right of N (u = 0.11 m), 5.5 cm wide: up the stem, then the upper bowl (2 cm
  straight, a semicircle of radius 2.5 cm down to the middle, 2 cm back to the stem), the lower
  bowl (3 cm, a semicircle of radius 2.5 cm, 3 cm back to the bottom of the stem): one continuous
  line, the lower bowl wider than the upper, as B is drawn.
- Pen-up between the letters: N ends at its top right, B starts at its bottom left; dragging the
  pen between them would draw a stroke that is not part of either letter, so the pen lifts off
  (5 cm off the detected board: more than the detector's 3 cm error, so it is clear of the true
  board whatever the error) and travels, as a writer does. Within a letter the pen stays down.

The detector (randomised)
-------------------------
The commander sees the board through a detector: its distance off by ±(1-3) cm
(``board_distance_error_m``, positive = detected farther than it is, so the commanded tip path
lies inside the true board; negative = in front of it) and its normal tilted by U(0°, 3°) about a
random axis in the board's plane. The pen's offset in the hand and the robot's own kinematics are
known exactly. The trial starts with the pen's tip hovering :data:`HOVER_GAP_M` = 2 cm in front
of the true board at N's first point, the same for every controller (the paper's "same initial
hand pose relative to the whiteboard").

Contract (the commander, as the paper)
--------------------------------------
The commander writes the palm reference: each letter's tip path on the detected board plane minus
the pen offset along the detected normal (the kernel controls the palm point), the palm's x on the
detected normal. Stages (each sent by :class:`kpid.sim.stages.StageLoop` once the previous ended):

1. **N**: waypoints, the tip to N's first point on the detected board in 1.0 s (pen down), then
   N's path at 4 cm/s (a careful writer's pace) through waypoints every 5 mm (10° on arcs: the
   kernel's C² spline through them rounds corners by well under a millimetre);
2. **travel** (pen up): the tip 5 cm off the detected board in 0.6 s, to 5 cm in front of B's
   first point in 1.2 s; no specs (the kernel's default impedance);
3. **B**: as N;
4. **lift**: the tip 5 cm off the board in 0.6 s; no specs.

Specs of the writing stages: on the detected board normal (into the board) ``constrained`` to
:data:`FORCE_BAND_N` = 3-5 N with the channel ``feedforward`` and ``stiffness`` 30 N/m — the
kernel's lower stiffness bound, which stands for the paper's "zero stiffness along the board
normal" (the band's centre, 4 N, is the force target: a felt nib lays a continuous line from
about 1 N, people press a whiteboard marker with a few newtons, and 4 N stays clear of zero by
more than the sensorless estimate's few-newton error while the drag stays near 1 N); in the
board plane ``tracking`` with the channel ``gain`` (``plane_channel``: ``reference`` is the
alternative, which keeps the in-plane stiffness at its default in every controller, the paper's
"remaining stiffness settings matched"). Timeouts 3 × the nominal durations. The kernel starts a
constrained feedforward spec's feedforward at its band's target (4 N here) for every controller
(:mod:`kpid.kernel.adaptation.state`): KPI adapts it, KPI-fixed holds it and MCC*'s admittance is
given it, which is the paper's "the same feedforward force"; joint PD has no force input.

Writing time, trace and metrics
-------------------------------
- Writing time: the pen-down part of each letter's stage, from its pen-down time (1.0 s after the
  stage was sent) to the stage's end (the contract completed or timed out: 0.5 s before the next
  stage is sent), at 500 Hz.
- Trace (:attr:`WritingInstance.trace`): every 500 Hz sample with the tip touching the board, in
  any stage (a drag during the pen-up travel marks the board too): time, the tip's (u, v) on the
  true board (the tip site projected onto its surface) [m], the normal force [N], the stage (1 N,
  2 travel, 3 B, 4 lift; 0 before the first).
- Nominal letters (:meth:`WritingInstance.nominal_uv`): the commander's tip paths projected onto
  the true board, in its (u, v): the ideal letters of :func:`nominal_strokes` up to the detector's
  tilt (≤ 2 mm).
- ``normal_force_mean_n``: the mean true tip–board normal force over the writing time (0 while
  off the board); ``normal_force_error_mean_n``: the mean |F − 4 N| (the band's centre) over it;
  ``contact_lost_fraction``: the fraction of the writing time without contact;
  ``path_error_rms_m``: the RMS over the trace's points of their distance, in the board plane, to
  the nearest point of the nominal letters; ``coverage_fraction``: the fraction of the nominal
  letters (sampled every 1 mm) within :data:`COVER_TOL_M` = 5 mm of a written point, per letter
  (``coverage_n``, ``coverage_b``) and both; ``normal_force_max_n``; ``trace_points``.

Status
------
Two stages: N legible, B legible (at the end of its stage, its coverage ≥ 90 %). progress =
stages / 2. Success, decided when B's stage has ended: both letters legible (coverage ≥ 0.9 each)
and ``path_error_rms_m`` ≤ 5 mm (5 % of the letter height: a legible, recognisable NB); otherwise
the trial fails then ("not legible: ..."). Failed early: the robot fell, the simulation diverged.
Trial limit 45 s of simulated time (from the first stage; nominally 22.3 s: N 9.05 s, the pen-up
travel 1.8 s, B 9.93 s, and 0.5 s before each next stage).

:func:`nominal_strokes`, :attr:`WritingInstance.trace` and :func:`trace_strokes` are what a
figure of the written strokes needs (:func:`plot_writing` draws one on a matplotlib axis).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from functools import lru_cache
from pathlib import Path

import mujoco
import numpy as np

from kpid.resources import models_dir
from kpid.sim.tasks.base import REVISE_AFTER_S, TaskError, TaskStatus, trial_seed
from kpid.sim.tasks.params import ParamTable, choice, fixed, signed, uniform

SCENE_PATH: Path = models_dir() / "scenes" / "writing.xml"
HAND = "right"

# -- the board, the pen ------------------------------------------------------------------------------
LETTERS_ORIGIN_PELVIS_M = (0.50, -0.05, 0.12)  # N's bottom-left on the board (nominal)
BOARD_NORMAL_PELVIS = (1.0, 0.0, 0.0)  # into the board
PEN_TIP_PALM_M = (0.15, 0.0, 0.0)
PEN_TIP_M = PEN_TIP_PALM_M[0]
HOVER_GAP_M = 0.02
FRICTION_RANGE = (0.15, 0.35)
PALM_PLACEMENT_TOL_M = 0.02

# -- the letters (board coordinates: u right as the robot sees it, v up) --------------------------------
LETTER_HEIGHT_M = 0.10
N_WIDTH_M = 0.07
B_START_U_M = 0.11  # 4 cm right of N
B_BOWL_RADIUS_M = 0.025
B_UPPER_STRAIGHT_M = 0.02
B_LOWER_STRAIGHT_M = 0.03
WAYPOINT_STEP_M = 0.005
ARC_STEP_RAD = math.radians(10.0)

# -- the detector ------------------------------------------------------------------------------------------
DISTANCE_ERROR_RANGE_M = (0.01, 0.03)
TILT_ERROR_MAX_RAD = math.radians(3.0)

# -- the contract --------------------------------------------------------------------------------------------
FORCE_TARGET_N = 4.0
FORCE_HALF_BAND_N = 1.0
FORCE_BAND_N = (FORCE_TARGET_N - FORCE_HALF_BAND_N, FORCE_TARGET_N + FORCE_HALF_BAND_N)
NORMAL_STIFFNESS_N_M = 30.0  # the kernel's lower translational bound: the paper's "zero stiffness"
PLANE_CHANNELS = ("gain", "reference")
WRITE_SPEED_M_S = 0.04
PEN_DOWN_S = 1.0
PEN_UP_M = 0.05
PEN_UP_S = 0.6
TRAVEL_S = 1.2
STAGES = ("N", "travel", "B", "lift")

# -- metrics, success -------------------------------------------------------------------------------------
COVER_TOL_M = 0.005
COVER_MIN = 0.90
PATH_RMS_MAX_M = 0.005
NOMINAL_STEP_M = 0.001
DURATION_S = 45.0
N_STAGES = 2
PELVIS_MIN_HEIGHT_M = 0.55
PELVIS_MAX_TILT_RAD = 0.6

_TWO_PI = 2.0 * math.pi


#: The writing task's parameters, in draw order (ranges: the module constants).
PARAMS = ParamTable("writing", (
    uniform("friction", "1", FRICTION_RANGE, "marker-on-whiteboard friction coefficient", bounds=(0.0, 2.0)),
    signed("board_distance_error_m", "m", DISTANCE_ERROR_RANGE_M,
           "detector's board distance error (+: detected farther than it is)", bounds=(-0.2, 0.2)),
    uniform("board_tilt_error_rad", "rad", (0.0, TILT_ERROR_MAX_RAD), "tilt of the detected board normal (3° at most)",
            bounds=(0.0, 0.5)),
    uniform("board_tilt_error_dir_rad", "rad", (0.0, _TWO_PI), "axis of that tilt in the board plane (0: the board's up)"),
    fixed("hover_gap_m", "m", HOVER_GAP_M, "the pen's tip this far in front of the true board at the start",
          bounds=(0.0, 0.1)),
    fixed("force_target_n", "N", FORCE_TARGET_N, "the normal force band's centre (the band is ±1 N about it)",
          bounds=(FORCE_HALF_BAND_N, 40.0)),
    choice("plane_channel", PLANE_CHANNELS, "the channel of the in-plane tracking spec", default="gain"),
))


@dataclass(frozen=True)
class WritingParams:
    """The parameters of one trial (:data:`PARAMS`)."""

    seed: int
    friction: float
    board_distance_error_m: float
    board_tilt_error_rad: float
    board_tilt_error_dir_rad: float
    hover_gap_m: float
    force_target_n: float
    plane_channel: str

    @classmethod
    def draw(cls, seed: int, overrides: Mapping | None = None) -> "WritingParams":
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5752495445]))  # "WRITE"
        return cls(seed=int(seed), **PARAMS.draw(rng, overrides))

    @property
    def force_band_n(self) -> tuple[float, float]:
        return (self.force_target_n - FORCE_HALF_BAND_N, self.force_target_n + FORCE_HALF_BAND_N)

    def as_dict(self) -> dict:
        return asdict(self)


# -- the letters ---------------------------------------------------------------------------------------------


def _line(a, b, step: float) -> np.ndarray:
    """Points from a (excluded) to b (included), at most ``step`` apart."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    n = max(1, int(math.ceil(np.linalg.norm(b - a) / step - 1e-9)))
    return a + np.outer(np.arange(1, n + 1) / n, b - a)


def _arc(centre, radius: float, a0: float, a1: float, step_rad: float) -> np.ndarray:
    """Points of an arc from angle a0 (excluded) to a1 (included)."""
    n = max(1, int(math.ceil(abs(a1 - a0) / step_rad - 1e-9)))
    ang = a0 + (a1 - a0) * np.arange(1, n + 1) / n
    return np.asarray(centre, dtype=float) + radius * np.column_stack([np.cos(ang), np.sin(ang)])


def _strokes(step: float, step_rad: float) -> list[tuple[str, np.ndarray]]:
    H, W, r = LETTER_HEIGHT_M, N_WIDTH_M, B_BOWL_RADIUS_M
    n_pts = [np.zeros((1, 2))]
    for a, b in (((0, 0), (0, H)), ((0, H), (W, 0)), ((W, 0), (W, H))):
        n_pts.append(_line(a, b, step))
    u0, au, al = B_START_U_M, B_UPPER_STRAIGHT_M, B_LOWER_STRAIGHT_M
    b_pts = [np.array([[u0, 0.0]]), _line((u0, 0), (u0, H), step),
             _line((u0, H), (u0 + au, H), step), _arc((u0 + au, 0.75 * H), r, 0.5 * math.pi, -0.5 * math.pi, step_rad),
             _line((u0 + au, 0.5 * H), (u0, 0.5 * H), step),
             _line((u0, 0.5 * H), (u0 + al, 0.5 * H), step), _arc((u0 + al, 0.25 * H), r, 0.5 * math.pi, -0.5 * math.pi, step_rad),
             _line((u0 + al, 0.0), (u0, 0.0), step)]
    return [("N", np.vstack(n_pts)), ("B", np.vstack(b_pts))]


def nominal_strokes(step_m: float = NOMINAL_STEP_M) -> list[tuple[str, np.ndarray]]:
    """The nominal letters: ``[("N", (n, 2)), ("B", (m, 2))]``, each a continuous pen-down line in
    the board's (u, v) [m] (u to the right as the robot sees the board, v up, the origin at N's
    bottom-left), sampled at most ``step_m`` apart on lines and arcs, in writing order."""
    return _strokes(step_m, step_m / B_BOWL_RADIUS_M)


def letter_waypoints() -> list[tuple[str, np.ndarray]]:
    """The commander's tip waypoints per letter, (u, v): every 5 mm on lines, every 10° on arcs."""
    return _strokes(WAYPOINT_STEP_M, ARC_STEP_RAD)


def path_length(points: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())


def point_to_polyline(points, polyline) -> np.ndarray:
    """(n,) the distance of each point (n, 2) to the nearest point of ``polyline`` (m, 2)."""
    P = np.atleast_2d(np.asarray(points, dtype=float))
    A, B = polyline[:-1], polyline[1:]
    AB = B - A
    L2 = np.maximum((AB * AB).sum(axis=1), 1e-18)
    out = np.empty(len(P))
    for i, p in enumerate(P):
        t = np.clip(((p - A) * AB).sum(axis=1) / L2, 0.0, 1.0)
        q = A + t[:, None] * AB - p
        out[i] = math.sqrt(float((q * q).sum(axis=1).min()))
    return out


def trace_scores(uv, nominal: Sequence[tuple[str, np.ndarray]], cover_tol_m: float = COVER_TOL_M) -> dict:
    """Scores of a written trace ``uv`` (n, 2) against nominal letters ``[(name, (m, 2)), ...]``
    (each sampled densely, e.g. :func:`nominal_strokes`): ``path_error_rms_m`` (RMS distance of the
    trace's points to the nearest letter; None without points) and ``coverage`` {name: fraction of
    the letter's samples within ``cover_tol_m`` of a trace point}."""
    uv = np.asarray(uv, dtype=float).reshape(-1, 2)
    if len(uv):
        d = np.min(np.column_stack([point_to_polyline(uv, pl) for _, pl in nominal]), axis=1)
        rms = float(math.sqrt(float(np.mean(d * d))))
    else:
        rms = None
    cov = {}
    for name, pl in nominal:
        if not len(uv):
            cov[name] = 0.0
            continue
        hit = np.zeros(len(pl), dtype=bool)
        for k in range(0, len(uv), 2000):
            c = uv[k:k + 2000]
            d2 = ((pl[:, None, :] - c[None, :, :]) ** 2).sum(axis=2)
            hit |= d2.min(axis=1) <= cover_tol_m * cover_tol_m
        cov[name] = float(hit.mean())
    return {"path_error_rms_m": rms, "coverage": cov}


def trace_strokes(trace: Mapping, gap_s: float = 0.01) -> list[np.ndarray]:
    """The trace's (u, v) split into continuous strokes (a new one after a gap in contact longer
    than ``gap_s``): a list of (k, 2) arrays, for drawing."""
    t = np.asarray(trace["t_s"], dtype=float)
    uv = np.asarray(trace["uv_m"], dtype=float).reshape(-1, 2)
    if not len(t):
        return []
    cuts = np.flatnonzero(np.diff(t) > gap_s) + 1
    return [s for s in np.split(uv, cuts) if len(s)]


def plot_writing(ax, trace: Mapping | None = None, nominal=None, label: str | None = None, nominal_style=None, style=None):
    """Draw the nominal letters (dashed grey) and a trace's strokes on a matplotlib axis, in cm,
    as the robot sees the board (u right, v up); equal aspect."""
    nominal = nominal_strokes() if nominal is None else nominal
    ns = {"color": "0.6", "linestyle": "--", "linewidth": 1.0, **(nominal_style or {})}
    for k, (_, pl) in enumerate(nominal):
        ax.plot(100 * pl[:, 0], 100 * pl[:, 1], label="nominal" if k == 0 else None, **ns)
    if trace is not None:
        st = {"color": "tab:blue", "linewidth": 1.6, **(style or {})}
        for k, s in enumerate(trace_strokes(trace)):
            ax.plot(100 * s[:, 0], 100 * s[:, 1], label=label if k == 0 else None, **st)
    ax.set_aspect("equal")
    ax.set_xlabel("u [cm]")
    ax.set_ylabel("v [cm]")
    return ax


# -- the robot -------------------------------------------------------------------------------------------------


@lru_cache(maxsize=1)
def _robot_model():
    from kpid.robot_model import RobotModel

    return RobotModel.load()


def stance_q_motor() -> np.ndarray:
    from kpid.backend.params import SimParams
    from kpid.backend.tracker import stance_q_motor as _stance

    return _stance(SimParams())


def writing_rot(normal) -> np.ndarray:
    """(3,3) the writing palm orientation (palm → frame) for a board normal (into the board): the
    palm's x (the pen) along it, its z up (made normal to it), y = z × x."""
    x = np.asarray(normal, dtype=float)
    x = x / np.linalg.norm(x)
    z = np.array([0.0, 0.0, 1.0]) - x * x[2]
    z /= np.linalg.norm(z)
    return np.column_stack([x, np.cross(z, x), z])


def pen_reach(rm=None):
    """The right hand's :class:`kpid.sim.reach.GripReach` with the pen's axis (the palm's x) as its grip axis."""
    from kpid.sim.reach import GripReach

    return GripReach(rm if rm is not None else _robot_model(), HAND, stance_q_motor(), grip_axis_palm=(1.0, 0.0, 0.0))


@lru_cache(maxsize=8)
def _hover_arm(gap_key: float) -> tuple[float, ...]:
    n = np.asarray(BOARD_NORMAL_PELVIS)
    palm = np.asarray(LETTERS_ORIGIN_PELVIS_M) - (gap_key + PEN_TIP_M) * n
    sol = pen_reach().grip(palm, n, spins=[0.0])
    if not sol.reached:
        raise TaskError("no arm posture holds the pen at the board's first letter", sol.pos_error_m)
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
    def __init__(self, m):
        def get(kind, name):
            i = mujoco.mj_name2id(m, kind, name)
            if i < 0:
                raise TaskError("the model lacks a writing scene element (build the backend with scene=WritingInstance.scene_path)",
                                name)
            return i

        B, G, J, S = mujoco.mjtObj.mjOBJ_BODY, mujoco.mjtObj.mjOBJ_GEOM, mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_SITE
        self.board = get(B, "writing_board")
        self.surface = get(G, "writing_board_surface")
        self.pen = get(B, "writing_pen")
        self.tip_geom = get(G, "writing_pen_tip")
        j = get(J, "writing_pen_free")
        self.pen_q, self.pen_v = int(m.jnt_qposadr[j]), int(m.jnt_dofadr[j])
        self.tip = get(S, "writing_pen_tip")
        self.palm = get(S, "right_palm")
        self.grasp = get(mujoco.mjtObj.mjOBJ_EQUALITY, "writing_pen_grasp")


class Plane:
    """A board plane in the pelvis frame: a point on it, the normal into it, and its (u, v) axes
    (v up made normal to the normal, u = normal × v: to the right as the robot sees it)."""

    def __init__(self, point, normal):
        self.point = np.asarray(point, dtype=float)
        n = np.asarray(normal, dtype=float)
        self.normal = n / np.linalg.norm(n)
        v = np.array([0.0, 0.0, 1.0]) - self.normal * self.normal[2]
        self.v = v / np.linalg.norm(v)
        self.u = np.cross(self.normal, self.v)

    def project(self, p) -> np.ndarray:
        """Points (…, 3) projected onto the plane (along its normal)."""
        p = np.asarray(p, dtype=float)
        return p - np.multiply.outer((p - self.point) @ self.normal, self.normal)

    def at(self, origin, uv) -> np.ndarray:
        """(k, 3) the points origin + u·û + v·v̂ for uv (k, 2)."""
        uv = np.atleast_2d(uv)
        return np.asarray(origin, dtype=float) + uv[:, :1] * self.u + uv[:, 1:2] * self.v

    def uv(self, origin, p) -> np.ndarray:
        """(k, 2) the in-plane coordinates of points p (k, 3) about origin."""
        d = np.atleast_2d(p) - np.asarray(origin, dtype=float)
        return np.column_stack([d @ self.u, d @ self.v])


class WritingInstance:
    """One writing trial (module docstring). Built by :meth:`WritingTask.instance`."""

    scene_path: Path = SCENE_PATH
    duration_s: float = DURATION_S
    name = "writing"

    def __init__(self, p: WritingParams):
        self.p = p
        self.params = p.as_dict()
        self._ids: _Ids | None = None
        self._c6 = np.zeros(6)
        self._reset_record()

    def _reset_record(self) -> None:
        self.stage = 0  # contracts sent (1 N, 2 travel, 3 B, 4 lift)
        self._t_sent: list[float] = []
        self._tr_t: list[float] = []
        self._tr_uv: list[tuple[float, float]] = []
        self._tr_f: list[float] = []
        self._tr_stage: list[int] = []
        self._d2_sum = 0.0
        self._cover_hit: list[np.ndarray] = []
        self._win: dict[int, list[tuple[float, float]]] = {1: [], 3: []}  # write stage -> [(t, force)]
        self._win_end: dict[int, float] = {}
        self._wsum = np.zeros(4)  # over the writing windows: samples, sum F, sum |F - target|, samples without contact
        self.force = 0.0
        self.in_contact = False
        self._f_max = 0.0
        self._legible = {"N": False, "B": False}
        self._done: tuple[bool, str] | None = None  # (success, reason) once B's stage has ended

    # -- set-up -------------------------------------------------------------------------------------------
    def initial_q_motor(self) -> np.ndarray:
        """(29,) the stance, default left arm, the right hand holding the pen's tip 2 cm (the hover
        gap) in front of the board at N's first point, in the writing posture."""
        q = stance_q_motor()
        q[_robot_model().arm_motor_idx[HAND]] = _hover_arm(round(self.p.hover_gap_m, 9))
        return q

    def setup(self, backend) -> None:
        """Put the pen in the palm and weld it, place the board the hover gap in front of the pen's
        actual tip (square to the stance), set the friction; the commander's planes and letters."""
        m, d = backend.mj_model, backend.mj_data
        ids = self._ids = _Ids(m)
        p = self.p
        mujoco.mj_kinematics(m, d)
        pel = backend.root_body
        self.pelvis_pos = d.xpos[pel].copy()
        self.pelvis_rot = Rp = d.xmat[pel].reshape(3, 3).copy()
        palm_w = d.site_xpos[ids.palm].copy()
        palm_rot = d.site_xmat[ids.palm].reshape(3, 3).copy()
        # the pen: its frame on the palm frame
        d.qpos[ids.pen_q:ids.pen_q + 3] = palm_w
        d.qpos[ids.pen_q + 3:ids.pen_q + 7] = _quat_of_mat(palm_rot)
        d.qvel[ids.pen_v:ids.pen_v + 6] = 0.0
        tip_w = palm_w + palm_rot @ np.asarray(PEN_TIP_PALM_M)
        tip_pel = Rp.T @ (tip_w - self.pelvis_pos)
        hover = np.asarray(LETTERS_ORIGIN_PELVIS_M) - p.hover_gap_m * np.asarray(BOARD_NORMAL_PELVIS)
        off = float(np.linalg.norm(tip_pel - hover))
        if off > PALM_PLACEMENT_TOL_M:
            raise TaskError("the pen is not at the board's first letter: reset the backend with initial_q_motor()", round(off, 4))
        # the board: level, square to the stance's heading, its surface the gap in front of the tip
        yaw = math.atan2(Rp[1, 0], Rp[0, 0])
        Rb = self.board_rot = _rotz(yaw)
        n_w = Rb[:, 0]
        origin_w = tip_w + p.hover_gap_m * n_w
        m.body_pos[ids.board] = origin_w
        m.body_quat[ids.board] = _quat_of_mat(Rb)
        m.geom_friction[ids.surface, 0] = p.friction
        self.board_origin_w = origin_w
        # planes, pelvis frame: the true board and the detected one
        self.true_plane = Plane(Rp.T @ (origin_w - self.pelvis_pos), Rp.T @ n_w)
        tp = self.true_plane
        ang = p.board_tilt_error_dir_rad
        axis = math.cos(ang) * tp.v + math.sin(ang) * tp.u
        n_est = _rot_about(axis, p.board_tilt_error_rad) @ tp.normal
        self.est_plane = Plane(tp.point + p.board_distance_error_m * tp.normal, n_est)
        self.tip0_pelvis = tip_pel
        self.est_origin = self.est_plane.project(tip_pel)
        self.true_origin = tp.point.copy()
        self._nominal_uv = self._project_letters(NOMINAL_STEP_M)
        mujoco.mj_setConst(m, mujoco.MjData(m))
        self._reset_record()
        self._cover_hit = [np.zeros(len(pl), dtype=bool) for _, pl in self._nominal_uv]
        d.eq_active[ids.grasp] = 1
        mujoco.mj_forward(m, d)

    def _need(self) -> _Ids:
        if self._ids is None:
            raise TaskError("call setup(backend) first")
        return self._ids

    def _project_letters(self, step: float) -> list[tuple[str, np.ndarray]]:
        """The commander's tip paths (on the detected plane) projected onto the true board, (u, v)."""
        out = []
        for name, uv in nominal_strokes(step):
            P = self.est_plane.at(self.est_origin, uv)
            out.append((name, self.true_plane.uv(self.true_origin, self.true_plane.project(P))))
        return out

    def nominal_uv(self) -> list[tuple[str, np.ndarray]]:
        """The nominal letters on the true board of this trial (module docstring), 1 mm samples."""
        self._need()
        return self._nominal_uv

    def tip_paths(self) -> list[tuple[str, np.ndarray]]:
        """The commander's tip waypoints per letter, (k, 3) on the detected plane, pelvis frame."""
        self._need()
        return [(name, self.est_plane.at(self.est_origin, uv)) for name, uv in letter_waypoints()]

    # -- the contracts ----------------------------------------------------------------------------------------
    def _palm(self, tip) -> tuple[float, ...]:
        return tuple(float(x) for x in np.asarray(tip) - PEN_TIP_M * self.est_plane.normal)

    def _quat(self) -> tuple[float, ...]:
        from kpid.kernel.so3 import matrix_to_quat_wxyz

        return tuple(float(x) for x in matrix_to_quat_wxyz(writing_rot(self.est_plane.normal)))

    def _write_specs(self) -> list:
        from kpid.wire import PlaneNormalDirection, PlaneTangentDirection, Spec

        n = tuple(float(x) for x in self.est_plane.normal)
        return [
            Spec(name="board_normal", hand=HAND, direction=PlaneNormalDirection(normal=n, frame="pelvis"),
                 requirement="constrained", force_range=self.p.force_band_n, channels=["feedforward"],
                 stiffness=NORMAL_STIFFNESS_N_M),
            Spec(name="board_plane", hand=HAND, direction=PlaneTangentDirection(normal=n, frame="pelvis"),
                 requirement="tracking", channels=[self.p.plane_channel]),
        ]

    def _contract(self, stage: str, motion, specs: list, nominal_s: float, desc: str):
        from kpid.wire import Contract, HandMotions, check_contract

        c = Contract(id=f"writing-{self.p.seed}-{stage}", description=desc, motions=HandMotions(right=motion), specs=specs,
                     duration_s=None, timeout_s=max(5.0, 3.0 * nominal_s))
        return check_contract(c)

    def letter_contract(self, letter: str):
        """A letter's stage: pen down onto its first point, then its path at the writing speed."""
        from kpid.wire import Waypoint, WaypointsMotion

        tips = dict(self.tip_paths())[letter]
        q = self._quat()
        t = PEN_DOWN_S
        wps = [Waypoint(pos_m=self._palm(tips[0]), quat_wxyz=q, time_s=t)]
        for a, b in zip(tips[:-1], tips[1:]):
            t += float(np.linalg.norm(b - a)) / WRITE_SPEED_M_S
            wps.append(Waypoint(pos_m=self._palm(b), time_s=t))
        lo, hi = self.p.force_band_n
        desc = (f"Write the letter {letter} ({100 * LETTER_HEIGHT_M:g} cm tall) on the whiteboard with the marker in the right "
                f"hand: track the letter in the board plane, press the board with {lo:g}-{hi:g} N along its normal "
                f"(feedforward force, no stiffness along the normal).")
        return self._contract(letter, WaypointsMotion(frame="pelvis", waypoints=wps), self._write_specs(), t, desc)

    def travel_contract(self):
        """Pen up: the tip off the detected board, to in front of B's first point."""
        from kpid.wire import Waypoint, WaypointsMotion

        paths = dict(self.tip_paths())
        n = self.est_plane.normal
        q = self._quat()
        wps = [Waypoint(pos_m=self._palm(paths["N"][-1] - PEN_UP_M * n), quat_wxyz=q, time_s=PEN_UP_S),
               Waypoint(pos_m=self._palm(paths["B"][0] - PEN_UP_M * n), time_s=PEN_UP_S + TRAVEL_S)]
        return self._contract("travel", WaypointsMotion(frame="pelvis", waypoints=wps), [], PEN_UP_S + TRAVEL_S,
                              f"Lift the marker {100 * PEN_UP_M:g} cm off the board and move it in front of where B starts.")

    def lift_contract(self):
        from kpid.wire import LineMotion

        off = tuple(float(x) for x in -PEN_UP_M * self.est_plane.normal)
        return self._contract("lift", LineMotion(frame="pelvis", offset_m=off, duration_s=PEN_UP_S), [], PEN_UP_S,
                              f"Lift the marker {100 * PEN_UP_M:g} cm off the board.")

    def contract(self, backend=None):  # noqa: ARG002 - the board was detected at setup
        """Stage 1 (N). Its send time (for the writing window) is that of the first :meth:`update` after it."""
        self._need()
        self.stage = 1
        self._t_sent = [None]
        return self.letter_contract("N")

    def revise(self, backend, t_s: float):  # noqa: ARG002
        """The next stage once the previous one has ended (module docstring), or None after the lift."""
        self._need()
        t_end = float(t_s) - REVISE_AFTER_S
        if self.stage in (1, 3):
            self._close_window(self.stage, t_end)
        if self.stage == 1:
            self.stage = 2
            self._t_sent.append(float(t_s))
            return self.travel_contract()
        if self.stage == 2:
            self.stage = 3
            self._t_sent.append(float(t_s))
            return self.letter_contract("B")
        if self.stage == 3:
            self._finish()
            self.stage = 4
            self._t_sent.append(float(t_s))
            return self.lift_contract()
        return None

    def _close_window(self, stage: int, t_end: float) -> None:
        self._win_end[stage] = t_end
        w = self._win[stage]
        while w and w[-1][0] > t_end + 1e-9:  # the stage had ended: its hold until the next stage is not writing
            self._add_sample(w.pop()[1], -1.0)
        name = "N" if stage == 1 else "B"
        self._legible[name] = self.coverage()[name] >= COVER_MIN

    def _finish(self) -> None:
        cov = self.coverage()
        rms = self.path_error_rms()
        bad = [f"{k} covered {100 * v:.0f} % < {100 * COVER_MIN:.0f} %" for k, v in cov.items() if v < COVER_MIN]
        if rms is None or rms > PATH_RMS_MAX_M:
            bad.append("nothing written" if rms is None else f"path error {1e3 * rms:.1f} mm RMS > {1e3 * PATH_RMS_MAX_M:g} mm")
        if bad:
            self._done = (False, "not legible: " + "; ".join(bad))
        else:
            self._done = (True, f"NB written: coverage N {100 * cov['N']:.0f} %, B {100 * cov['B']:.0f} %, "
                                f"path error {1e3 * rms:.1f} mm RMS")

    # -- per tick ---------------------------------------------------------------------------------------------
    def tip_board(self, backend) -> tuple[np.ndarray, float]:
        """((u, v) of the tip on the true board, its depth past the surface [m], + inside)."""
        ids = self._need()
        d = backend.mj_data
        tip_pel = self.pelvis_rot.T @ (d.site_xpos[ids.tip] - self.pelvis_pos)  # the stance's frame at setup
        tp = self.true_plane
        rel = tip_pel - self.true_origin
        return np.array([rel @ tp.u, rel @ tp.v]), float(rel @ tp.normal)

    def contact_force(self, backend) -> float:
        """The tip–board normal force [N] over the last physics step (0 without contact)."""
        ids = self._need()
        m, d = backend.mj_model, backend.mj_data
        ncon = d.ncon
        if ncon == 0:
            return 0.0
        g = d.contact.geom[:ncon]
        tg, sg = ids.tip_geom, ids.surface
        mine = np.flatnonzero(((g[:, 0] == tg) & (g[:, 1] == sg)) | ((g[:, 0] == sg) & (g[:, 1] == tg)))
        f = 0.0
        for i in mine:
            if d.contact.efc_address[i] < 0:
                continue
            mujoco.mj_contactForce(m, d, int(i), self._c6)
            f += float(self._c6[0])
        return f

    def update(self, backend, t_s: float) -> None:
        """500 Hz: the tip's contact force and position; the trace and the writing windows."""
        self._need()
        f = self.contact_force(backend)
        uv, _ = self.tip_board(backend)
        self._on_tick(float(t_s), f, uv)

    def _on_tick(self, t_s: float, force: float, uv) -> None:
        """Record one 500 Hz sample (the trace when touching, the writing window's force)."""
        if self.stage in (1, 3) and self._t_sent and self._t_sent[-1] is None:
            self._t_sent[-1] = t_s  # the first stage's send time: the first tick after contract()
        self.force = force
        self.in_contact = force > 0.0
        if self.in_contact:
            u, v = float(uv[0]), float(uv[1])
            self._tr_t.append(t_s)
            self._tr_uv.append((u, v))
            self._tr_f.append(force)
            self._tr_stage.append(self.stage)
            self._f_max = max(self._f_max, force)
            p = np.array([u, v])
            dmin = min(float(point_to_polyline(p, pl)[0]) for _, pl in self._nominal_uv)
            self._d2_sum += dmin * dmin
            for hit, (_, pl) in zip(self._cover_hit, self._nominal_uv):
                dd = pl - p
                hit |= (dd * dd).sum(axis=1) <= COVER_TOL_M * COVER_TOL_M
        if self.stage in (1, 3) and self.stage not in self._win_end:
            t0 = self._t_sent[-1]
            if t0 is not None and t_s >= t0 + PEN_DOWN_S - 1e-9:
                self._win[self.stage].append((t_s, force))
                self._add_sample(force, 1.0)

    def _add_sample(self, force: float, sign: float) -> None:
        w = self._wsum
        w[0] += sign
        w[1] += sign * force
        w[2] += sign * abs(force - self.p.force_target_n)
        w[3] += sign * (force <= 0.0)

    # -- metrics -----------------------------------------------------------------------------------------------
    @property
    def trace(self) -> dict:
        """The written trace (module docstring): ``t_s`` (n,), ``uv_m`` (n, 2), ``force_n`` (n,), ``stage`` (n,)."""
        return {"t_s": np.asarray(self._tr_t, dtype=float), "uv_m": np.asarray(self._tr_uv, dtype=float).reshape(-1, 2),
                "force_n": np.asarray(self._tr_f, dtype=float), "stage": np.asarray(self._tr_stage, dtype=int)}

    def coverage(self) -> dict[str, float]:
        return {name: float(hit.mean()) for (name, _), hit in zip(self._nominal_uv, self._cover_hit)}

    def coverage_fraction(self) -> float:
        """The fraction of both letters' nominal samples within :data:`COVER_TOL_M` of the trace."""
        n = sum(len(h) for h in self._cover_hit)
        return float(sum(int(h.sum()) for h in self._cover_hit) / n) if n else 0.0

    def path_error_rms(self) -> float | None:
        n = len(self._tr_t)
        return math.sqrt(self._d2_sum / n) if n else None

    def window_stats(self) -> dict:
        """Force and contact over the writing time so far (both letters' windows)."""
        n, f, e, lost = self._wsum.tolist()
        n = int(round(n))
        if n <= 0:
            return {"normal_force_mean_n": None, "normal_force_error_mean_n": None, "contact_lost_fraction": None,
                    "writing_time_s": 0.0}
        return {"normal_force_mean_n": f / n, "normal_force_error_mean_n": e / n, "contact_lost_fraction": lost / n,
                "writing_time_s": n * 0.002}

    # -- status ------------------------------------------------------------------------------------------------
    def status(self, backend, t_s: float) -> TaskStatus:
        self._need()
        d = backend.mj_data
        stages = int(self._legible["N"]) + int(self._legible["B"])
        reason, failed, success = "", False, False
        pel = backend.root_body
        pz = float(d.xpos[pel][2])
        tilt = math.acos(max(-1.0, min(1.0, float(d.xmat[pel][8]))))
        if self._done is not None:
            success, reason = self._done
            failed = not success
        elif not (np.all(np.isfinite(d.qpos)) and d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number == 0):
            failed, reason = True, "the simulation diverged"
        elif pz < PELVIS_MIN_HEIGHT_M or tilt > PELVIS_MAX_TILT_RAD:
            failed, reason = True, f"the robot fell (pelvis at {pz:.2f} m, tilted {tilt:.2f} rad)"
        cov = self.coverage()
        metrics = {
            **self.window_stats(),
            "path_error_rms_m": self.path_error_rms(),
            "coverage_fraction": self.coverage_fraction(),
            "coverage_n": cov.get("N", 0.0),
            "coverage_b": cov.get("B", 0.0),
            "normal_force_n": self.force,
            "normal_force_max_n": self._f_max,
            "in_contact": bool(self.in_contact),
            "trace_points": len(self._tr_t),
            "stages_completed": stages,
            "stage": self.stage,
            "pelvis_height_m": pz,
        }
        return TaskStatus(progress=stages / N_STAGES, success=success, failed=failed, reason=reason, metrics=metrics)


class WritingTask:
    """The writing task family: ``instance(seed, overrides)`` draws one trial's parameters."""

    name = "writing"

    def params(self) -> ParamTable:
        return PARAMS

    def instance(self, seed: int, overrides: Mapping | None = None) -> WritingInstance:
        return WritingInstance(WritingParams.draw(trial_seed(seed), overrides))
