"""The door task: grasp a lever handle, unlatch, pull the door open while stepping back, swing it
open further and walk through the doorway (paper Sec. "Door Opening and Passage").

The paper: "The robot must grasp the handle, open the door while stepping backward to avoid its
swing, then open it further and walk through"; "the robot cannot initially observe the full door
and therefore cannot accurately estimate its opening trajectory"; the agent "selects a handle
grasp point and assigns rotational tracking to turn the handle and release the latch. With only
part of the door visible, it combines backward stepping with a leftward hand reach and assigns
compliant requirements in all directions for opening"; five progress stages "grasping,
unlatching, stepping back, swinging the door open, and walking through"; "Completion requires
both feet and the torso to pass through the doorway". Scene: ``kpid/models/scenes/door.xml``.

Every number below was chosen from that description, from common interior-door hardware and
from the G1's reach (ArmIK, :mod:`kpid.sim.reach`) before any of kpid's controllers ran on this
scene; none was tuned on a controller's outcome, except the walk-through stages' (stage 5 below:
redesigned after the first KPI trial, seed 0, failed the walk). Units SI, angles in rad. The door frame D: origin
at the hinge axis on the floor, x through the wall (away from the robot), y to the robot's left,
z up; the robot starts facing +x (the stance's pelvis 0.784 m above the floor, its shoulder
joints 0.29 m above the pelvis, 0.10 m to either side).

The door and the wall
---------------------
- A left-hinged leaf that opens toward the robot (it must pull): the hinge on the robot's left is
  what the paper's "leftward hand reach" implies (pulling a left-hinged door swings its handle back
  and to the left). Width W ~ U(0.80, 0.90) m (interior leaves, DIN 18101 / 2'8"-3'0"), height
  1.985 m (DIN 18101), thickness 0.040 m (interior leaves are 35-44 mm), 10 mm above the floor;
  mass ~ U(15, 25) kg (hollow-core 10-15 kg, solid-core 20-35 kg), a uniform plate (its inertia
  about the hinge m (W^2 + t^2)/3: 3.2-6.8 kg m^2). 3 mm gaps to the jambs.
- The wall 0.10 m thick, 2.5 m on each side of the doorway (the robot cannot walk round it), the
  header at 2.03 m. The closed leaf rests on the stop strips on the jambs' far side (the hinge's
  lower limit); a floor stop at 100 degrees (the upper limit).
- Hinge friction (three butt hinges and the closer's arm): a dry friction torque ~ U(0.2, 1.0) N*m.
- Door closer: a light one (a residential interior door's, below EN 1154 size 1's 9 N*m): a
  preloaded torsion spring, closing torque tau_c(theta) = tau_0 + k_c theta with tau_0 ~ U(3, 6) N*m
  at the closed position and a rate k_c ~ U(0.5, 2.0) N*m/rad (4-9 N*m at 90 degrees), and a
  hydraulic damper that acts on closing: its coefficient c is the one with which the spring moves
  the (overdamped) door from 90 to 12 degrees in T_close ~ U(5, 8) s (ADA 404.2.8.1: at least 5 s),
  c = T_close / int_{12 deg}^{90 deg} dtheta / (tau_c(theta) - tau_friction): 9-45 N*m*s/rad. On
  opening the closer's check valve lets the oil by: a tenth of c (an assumption). At the handle
  (0.74 m from the hinge) the closer resists a pull with 4-10 N over 0-50 degrees, the hinge
  friction with 0.3-1.4 N more.

The lever handle and the latch
------------------------------
- Lever furniture on a rose on the robot-side face: the spindle at the backset 0.06 m from the free
  edge (the common 55-60 mm), the lever bar (19 mm, a capsule) 0.06 m off the face, pointing from
  the spindle toward the hinge, length L ~ U(0.11, 0.14) m; 0.25 kg (zinc alloy). It turns 45
  degrees down to the rose's stop (common lever furniture: 40-45 degrees).
- Handle height h (the bar's axis above the floor) ~ U(0.90, 0.98) m: interior handles sit at
  0.90-1.05 m (ADA 34-48 in; DIN 18101 1.05 m); the G1's shoulder joints are 1.07 m above the floor.
  ArmIK reaches every stage's targets over this range with every joint at least 0.15 rad inside its
  limits for seeds 0-9 (the grasp 0.7, the lever turned 0.6, the pull 0.4, the push 0.45, the
  pre-grasp point 0.15; tests/test_door_scene.py); the lower part of the common range was chosen
  because it is the part the G1 reaches comfortably.
- Return spring (the sprung rose and the latch's spring): a torque ~ U(0.3, 0.6) N*m at rest (more
  than the lever's own 0.07 N*m weight moment: it does not droop) rising linearly to ~ U(1.0, 1.6)
  N*m at the 45-degree stop (13-21 N at the grip, under ADA's 22 N operating-force limit).
- Latch: a tubular latch whose bolt is withdrawn from the strike once the lever has turned past
  theta_latch ~ U(30, 40) degrees (most of the 45-degree travel). With the bolt out, a closed door
  moves only within the bolt's 2 mm play in the strike (measured at the free edge). Once the free
  edge has moved 15 mm off the strike (the bolt's thickness and the strike's lip) the bolt no
  longer reaches it. A bolt that springs out (the lever let go below theta_latch) while the edge is
  still within those 15 mm catches the strike's lip: the door cannot open further until the lever
  turns again. A door swinging shut rides the bolt over its bevel and latches again. "Unlatched" =
  the edge has passed the 15 mm with the bolt withdrawn.

The hands
---------
- The **left** hand works the lever (the lever is on the robot's left-front; it turns the lever
  and pulls with the palm yawing with the door up to 50-60 degrees with 0.5-1.1 rad of joint
  margin, where the right hand, its palm turned the same way, runs out of reach past 30-40
  degrees), which leaves the right hand free to go round the door's free edge while the left still
  holds the door against its closer.
- Grasp: overhand, fingers toward the door, the palm on the bar, the bar across the palm (the palm
  frame's z along the lever). kpid's G1 hand is a 13 x 6.7 x 10.6 cm block: its palm point sits 4.5
  cm behind the bar (so the block's front, 9 cm ahead of the palm point, stays 1.5 cm off the door's
  face, the fingers over the bar) and 5.5 cm above its axis (the palm surface, 4.5 cm from the palm
  point, on the bar's top), its 10.6 cm centred on the lever's free length beyond a 15 mm neck. A
  palm facing the door with the fingers down (a hook grip) is out of reach (2-7 mm residuals at the
  joint limits, scanned on the right arm, the left's mirror image). The hand closes (the weld ``door_grasp`` between the left palm and the lever's grip
  site, put where the palm is, so the weld starts without error) at the end of the approach stage
  if the palm point is within 2.5 cm of the grasp point and its orientation within 25 degrees (a
  three-fingered hand closing round a 19 mm bar captures it from there); otherwise the grasp is
  missed and the trial fails. The grasp breaks when, for 10 ms, the hand's force along the bar
  exceeds 40 N (it slides off), its force across the bar 80 N (the fingers are pried open) or its
  torque 4 N*m (the winch's thresholds, for the same hand on a bar of about the same size); the
  weld is then released and the trial fails. The commander opens the hand at the swing stage (the
  task releases the weld: the Dex3's fingers are not kpid's).
- Plain joint PD on IK postures along the true lever and door arcs (no controller of kpid's)
  grasps, unlatches and pulls the door past 40 degrees while the body steps back, with the grasp's
  force and torque under its thresholds (tests/test_door_scene.py): the task can be done.
- The right palm (its palm side faces left, as it hangs) pushes the leaf's far face near the free
  edge: reachable by ArmIK up to 18 cm left of the pelvis at 0.98 m above the floor (0.20 m above
  the pelvis), which sets the push's height and how far it swings the door.

The robot's placement and the detector
--------------------------------------
- The left palm's grasp point lies ~ U(0.28, 0.32) m ahead of the pelvis and ~ U(0.16, 0.20) m to
  its left (the overhand grasp's largest joint margins, 0.8 rad); ``setup`` places the wall and the
  door there relative to the robot's actual pelvis, so the robot stands in front of the doorway's
  latch side, 0.39-0.43 m from the leaf's face, inside its swing.
- The detector sees the handle and part of the door: the lever (grasp point) with an error
  ~ U(0, 0.01) m in a random direction; the hinge line, which it cannot see, off by
  ~ U(0.02, 0.05) m in a random horizontal direction; the leaf's width off by +-U(0.01, 0.04) m.
  Every arc the commander writes is about the estimated hinge (and sized from the estimated
  width), so it conflicts with the true hinge: compliance must absorb it. Its fresh observations
  between stages are the hands' own poses (proprioception; while the left hand holds the lever,
  the palm's yaw is the door's angle and its roll the lever's).

The stages (:class:`DoorCommander`; every contract validated by ``kpid.wire.check_contract``)
--------------------------------------------------------------------------------------------
1. **grasp** (approach, 3 s): the left palm to 8 cm behind and 4 cm above the estimated grasp point
   (2 s), then onto it (1 s), overhand; no specs. The hand closes when the stage has ended.
2. **unlatch** (3 s): the palm turns the lever 45 degrees about the estimated spindle (its path a
   circle about the spindle axis, the palm turning with it, 1.5 s), then, the lever held down,
   pulls the door 3 degrees open along the estimated arc (1 s: the edge 4-5 cm off the strike).
   Specs: *rotational tracking* about the lever's axis (the palm's x), tracking along the path's
   tangent, compliant across it and about the palm's other axes.
3. **step back** (pull, 4.5 s; contract 5 s): the hand pulls the door along the estimated arc to 50
   degrees, the lever let back up over the first 40 % (the door is off the strike), its path in the
   pelvis frame from where it is to 0.30 m ahead and 0.24 m left of the pelvis (the paper's leftward
   hand reach) while the body steps back 0.46-0.57 m and 0.24-0.33 m left (the tracker's base path:
   the pelvis where that hand position puts it), ending 1.0-1.15 m from the hinge, clear of the
   leaf (seeds 0-9). Specs:
   *compliant in all directions* (pelvis x, y, z) and about the palm's y and z, tracking about the
   lever's axis.
4. **swing open**, in two contracts: (a) *reach* (3 s): the left hand holds the door (compliant as
   in the pull); the right hand goes round the leaf's (estimated) free edge, 8 cm beyond it, to 2 cm
   off its far face 3 cm in from the edge, the palm toward it. (b) *swing* (4.6 s): the left hand
   opens (the weld released), lifts off the bar and tucks in front of the hip; the right palm's
   reference presses 8 cm into the far face (0.6 s), then sweeps along the estimated arc to 75
   degrees (3.5 s) while the body backs round the estimated hinge to the doorway's line (the leaf's
   width + 0.30 m from the hinge, 5 cm left of the doorway's centre line), outside the leaf's swing.
   Specs: the push *constrained* to 10-30 N into the leaf (along the right palm's y; ADA caps a
   door's opening force at 22 N), compliant in the face's plane and about every palm axis.
5. **walk through**, in three contracts (stages 6-8 of the commander; the paper's fifth stage):
   (a) *hold* (4 s; contract 4.3 s): the right palm's reference stays pressed 8 cm into the far
   face 3 cm in from the estimated free edge and opens the door from 75 to 90 degrees along the
   estimated arc, its offset from the pelvis going to (0.27, 0.15, 0.30) m while the body steps
   left, behind the leaf's edge; the back of the left hand (2.2 cm from its palm point) comes to
   the far face 3 cm nearer the hinge, 0.10 m above the pelvis, 4 cm off it half-way and pressed 8
   cm in at the end. Both hands *constrained* to 10-30 N along the palm's y (into the face),
   compliant in the face's plane and about every palm axis. (b) *walk-in* (contract: its motion
   + 0.3 s, 10-11 s for seeds 0-5): the right hand backs 6 cm off the face and tucks in; the back of the
   left hand holds the door (the same constrained push) and opens it on to 95 degrees (or its 100-degree
   stop) while the body first sidesteps right (2 s; the hand's reference offset going to 0.32 m
   left of the pelvis) lowering the pelvis 4 cm, then walks forward at 0.10 m/s cruise
   (trapezoidal speed, 20 % ramps) into the doorway beside the leaf while the hand slides along the
   face toward the hinge to 0.40 m from it (its offset going to 0.05 m ahead of the pelvis). (c)
   *walk* (contract: the walk + 1.0 s): the left hand backs off the face and tucks in, the right
   holds; the body walks (0.3 m/s cruise, trapezoidal) straight to 5 cm right of the estimated
   doorway's centre line (away from the leaf) and 0.45 m past the wall's far face. The closer
   then swings the door shut behind the robot.

   **These walk-through stages were redesigned after the first KPI trial (seed 0) failed the walk:
   the door closer shut the door on the robot.** That trial (progress 0.8) tucked both hands at the
   swing's end (75 degrees) and walked 0.4 m/s straight through; the closing leaf met the robot
   (4547 N leaf-robot contact). The hold and the walk-in keep a hand on the door until the body is
   in the doorway beside the leaf. While they were being made to work, runs on seeds 0 and 1 showed
   the stand-in tracker's feet falling behind a body faster than about 0.1 m/s: a trailing leg went
   straight and its next step's leg IK diverged, flinging the leg (into the leaf, 1-2 kN); hence
   the walk-in's slow cruise, the lowered pelvis (bent knees give a trailing foot room) and the
   trapezoidal speeds (a smoothstep's peak is 1.5 times its mean). The walk's 0.3 m/s is faster
   than that; with the pelvis lowered no leg failed in the runs made (seeds 0-5, KPI, 1 trial each).
   So these numbers were chosen after seeing results on seeds 0-3 (4 and 5 run after), unlike everything above; the
   scene, its randomisation and the success test are unchanged (c0bfb11). Held-out seeds 100-119
   are the test of this redesign. ArmIK reaches every hold and walk-in waypoint for seeds 0-9.

The body's motions are the stand-in tracker's (``backend.set_base_path``, commanded by the task in
``revise``, as a whole-body tracker takes a base command); the hands' references are in the pelvis
frame, so the commander subtracts the base motion it commands from the world paths it plans.

Status
------
progress = stages completed / 5: grasped (the hand closed at the end of the approach), unlatched
(the free edge past 15 mm with the bolt withdrawn, at any time), stepped back (when the pull has
ended: the pelvis at least 0.3 m behind its start along D's x, the door open at least 30 degrees,
the grasp held), swung open (when the walk begins: the door open so far that the leaf's free edge
has crossed the doorway's centre line, 62-63 degrees), walked through (success: every contact
sphere of both feet and every collision geom of the torso entirely 2 cm past the wall's far face,
x_D > 0.12 m; checked from the hold on). The commander's eight contracts map onto these five:
grasp, unlatch, pull (stepped back), reach + swing (swung open), hold + walk-in + walk (walked
through). Failed early: the grasp missed or lost, the door still latched after the unlatch
stage (the commander stops), the robot fell, the simulation diverged, or the walk's base path
ended 2 s ago without the robot through. Trial limit 45 s after the first contract (success
came at 40.7-42.2 s of simulated time, about 39.7-41.2 s after the first contract, for seeds 0-5: the
margin is small).

Metrics: ``stages_completed``, the five stage flags, ``door_angle_deg`` (now) and
``door_angle_max_deg``, ``lever_angle_max_deg``, ``latched`` (now), ``grasp_attached``,
``grasp_lost`` (0 or 1) and ``grasp_lost_reason``, ``peak_handle_force_n`` and
``peak_handle_torque_nm`` (the left palm's largest force and torque on the lever while it held
it), ``push_force_max_n`` (the right hand's largest contact force on the leaf),
``door_robot_contact_max_n`` (the leaf's largest contact force on any other part of the robot),
``frame_contact`` (the robot touched the wall or a jamb), ``base_back_max_m`` (how far the pelvis
stepped back from its start, along D's x), ``pelvis_x_door_m`` / ``pelvis_y_door_m`` (the pelvis
in D now).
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
from kpid.sim.tasks.box import _quat_of_mat, _rotz, _set_box_geom, _stance, _unit
from kpid.sim.tasks.params import ParamTable, signed, uniform

SCENE_PATH: Path = models_dir() / "scenes" / "door.xml"

_DEG = math.pi / 180.0

# -- the door and the wall ------------------------------------------------------------------------
DOOR_WIDTH_RANGE_M = (0.80, 0.90)
DOOR_MASS_RANGE_KG = (15.0, 25.0)
DOOR_HEIGHT_M = 1.985
DOOR_THICKNESS_M = 0.040
DOOR_UNDERCUT_M = 0.010
JAMB_GAP_M = 0.003
WALL_THICKNESS_M = 0.10
WALL_SEGMENT_M = 2.5
WALL_HEIGHT_M = 2.4
HEADER_BOTTOM_M = 2.03
DOOR_OPEN_MAX_RAD = 100.0 * _DEG
HINGE_FRICTION_RANGE_NM = (0.2, 1.0)
CLOSER_TORQUE_RANGE_NM = (3.0, 6.0)
CLOSER_RATE_RANGE_NM_RAD = (0.5, 2.0)
CLOSER_TIME_RANGE_S = (5.0, 8.0)
CLOSER_TIME_FROM_RAD, CLOSER_TIME_TO_RAD = 90.0 * _DEG, 12.0 * _DEG
CLOSER_OPENING_DAMPING_FRACTION = 0.1

# -- the lever and the latch -------------------------------------------------------------------------
BACKSET_M = 0.06
LEVER_STANDOFF_M = 0.06
LEVER_NECK_M = 0.015
LEVER_RADIUS_M = 0.0095
LEVER_MASS_KG = 0.25
LEVER_LENGTH_RANGE_M = (0.11, 0.14)
HANDLE_HEIGHT_RANGE_M = (0.90, 0.98)
LEVER_TRAVEL_RAD = 45.0 * _DEG
LEVER_TORQUE_REST_RANGE_NM = (0.3, 0.6)
LEVER_TORQUE_STOP_RANGE_NM = (1.0, 1.6)
LATCH_RELEASE_RANGE_RAD = (30.0 * _DEG, 40.0 * _DEG)
LATCH_PLAY_M = 0.002
LATCH_CLEAR_M = 0.015

# -- the grasp ---------------------------------------------------------------------------------------
HAND = "left"  # the hand on the lever
PUSH_HAND = "right"  # the hand that swings the door open
PALM_BEHIND_M = 0.045  # the palm point behind the bar (toward the robot)
PALM_ABOVE_M = 0.055  # ... and above its axis (palm surface 4.5 cm + the bar's 9.5 mm radius)
HAND_HALF_HEIGHT_M = 0.053  # the hand block along the palm's z, centred 1 cm off the palm point
HAND_BLOCK_Z_OFFSET_M = 0.010
PALM_SURFACE_M = 0.045  # the palm surface from the palm point (kpid's G1 hand)
GRASP_CAPTURE_M = 0.025
GRASP_CAPTURE_RAD = 25.0 * _DEG
GRASP_BREAK_ALONG_N = 40.0
GRASP_BREAK_ACROSS_N = 80.0
GRASP_BREAK_TORQUE_NM = 4.0
GRASP_BREAK_HOLD_S = 0.010

# -- the robot's placement and the detector ----------------------------------------------------------
GRASP_X_RANGE_M = (0.28, 0.32)
GRASP_Y_RANGE_M = (0.16, 0.20)
HANDLE_ERROR_RANGE_M = (0.0, 0.01)
HINGE_ERROR_RANGE_M = (0.02, 0.05)
WIDTH_ERROR_RANGE_M = (0.01, 0.04)

# -- the commander ------------------------------------------------------------------------------------
APPROACH_S = 3.0
PREGRASP_BACK_M, PREGRASP_UP_M, PREGRASP_AT_S = 0.08, 0.04, 2.0
LEVER_TURN_S = 1.5
AJAR_RAD = 3.0 * _DEG
AJAR_S = 1.0
UNLATCH_STAGE_S = 3.0
PULL_RAD = 50.0 * _DEG
PULL_S = 4.5
PULL_STAGE_S = 5.0
PULL_HAND_END_PELVIS = (0.30, 0.24)  # the left palm's (x, y) in the pelvis frame at the pull's end
LEVER_RETURN_FRACTION = 0.4  # the lever is let back up over this first part of the pull
REACH_S = (1.0, 2.0, 2.8)  # the right hand's waypoints round the door's edge
REACH_LIFT_PELVIS = (0.18, -0.22, 0.05)  # its first waypoint (pelvis frame)
REACH_BEYOND_M, REACH_OUT_M = 0.08, 0.04  # its second: beyond the edge, the palm this far off the far face
REACH_GAP_M = 0.02  # its last: the palm this far off the far face
REACH_STAGE_S = REACH_S[-1] + 0.2  # (the left hand's hold motion would never end the contract by itself)
PUSH_HEIGHT_ABOVE_PELVIS_M = 0.20
PUSH_IN_FROM_EDGE_M = 0.03
PUSH_DEPTH_M = 0.08
PUSH_FORCE_RANGE_N = (10.0, 30.0)
PRESS_S = 0.6
SWING_RAD = 75.0 * _DEG
SWING_S = 3.5
SWING_STAGE_S = PRESS_S + SWING_S + 0.5
SWING_BODY_CLEAR_M = 0.30  # the pelvis this much farther from the estimated hinge than the leaf's width at the swing's end
SWING_BODY_LEFT_M = 0.05  # ... and this far left of the estimated doorway's centre line
BACK_OFF_M = (-0.08, 0.0, 0.03)  # the left hand off the lever: up off the bar and back toward the body (door frame)
BACK_OFF_S = 0.6
TUCK = {"left": (0.15, 0.05, 0.05), "right": (0.20, -0.12, 0.0)}  # the hands in front of the hips, fingers forward
TUCK_S = 0.8
HAND_BACK_M = 0.022  # the back of kpid's hand block from its palm point (6.7 cm thick, the palm surface 4.5 cm)
HOLD_RAD = 90.0 * _DEG  # the hold stage opens the door this far
HOLD_S = 4.0  # (the body's sideways speed stays under about 0.1 m/s, as in the pull: the stand-in's stepping keeps up)
HOLD_STAGE_S = HOLD_S + 0.3
HOLD_RIGHT_PELVIS = (0.27, 0.15, 0.30)  # the right palm's reference (pressed into the far face) in the pelvis frame at the hold's end
HOLD_LEFT_PELVIS_XZ = (0.30, 0.10)  # the left hand's point (x, z) in the pelvis frame at the hold's end (its back on the face)
HOLD_LEFT_AT = 0.5  # the left hand 4 cm off the face at this fraction of the hold, pressed in at its end
WALK_IN_RAD = 95.0 * _DEG  # the walk-in pushes the door open this far (or to its stop)
WALK_IN_SIDESTEP_S = 2.0  # the walk-in: first the body steps right (the left hand's y offset reached) ...
WALK_IN_SPEED_M_S = 0.10  # ... then forward at this cruise speed, the hand sliding toward the hinge (the stand-in's
#   feet step one at a time, 0.6 s a step: much faster and a trailing leg goes straight, from where its next step can fail)
WALK_IN_FORWARD_MIN_S = 2.5
RAMP = 0.2  # body moves speed up and slow down over this fraction of their time (:func:`_ramp`)
WALK_IN_END_S = 0.3  # the contract's duration beyond its motion
WALK_IN_LEFT_PELVIS = (0.05, 0.32)  # the left hand's reference (x, y; pressed into the face) in the pelvis frame at the walk-in's end
WALK_IN_LOWER_M = 0.04  # the pelvis lowered this much during the sidestep, and kept low through the walk: bent knees
#   give the stand-in's legs room for a trailing foot (a straight knee at a step's lift-off made its leg IK diverge)
HOLD_LET_GO_M = 0.40  # the left hand's contact this far from the estimated hinge at the walk-in's end (where it lets go)
LET_GO_OFF_M = 0.06  # a hand backs this far off the door's face when it lets go ...
LET_GO_S = 0.4  # ... in this time
WALK_SPEED_M_S = 0.3
WALK_START_S = 0.2
WALK_RIGHT_M = 0.05
WALK_PAST_M = 0.45  # the pelvis this far past the wall's far face at the walk's end
N_PATH = 9  # waypoints per planned arc

# -- status -------------------------------------------------------------------------------------------
PASS_MARGIN_M = 0.02
STEPPED_BACK_M = 0.3
STEPPED_BACK_DOOR_RAD = 30.0 * _DEG
WALK_GRACE_S = 2.0
PELVIS_MIN_HEIGHT_M = 0.45
PELVIS_MAX_TILT_RAD = 0.6
DURATION_S = 45.0
N_STAGES = 5


def _smooth(u: float) -> float:
    """Smoothstep 3u^2 - 2u^3 on [0, 1] (starts and ends at rest)."""
    u = min(max(u, 0.0), 1.0)
    return u * u * (3.0 - 2.0 * u)


def _ramp(u: float, r: float = 0.2) -> float:
    """The distance fraction at time fraction u of a move at constant speed with linear speed-up
    and slow-down ramps over the first and last fractions ``r`` (0 < r <= 0.5): a trapezoidal speed,
    its cruise 1 / (1 - r) times the mean (a smoothstep's peak is 1.5 times its mean)."""
    u = min(max(u, 0.0), 1.0)
    v = 1.0 / (1.0 - r)
    if u < r:
        return 0.5 * v * u * u / r
    if u > 1.0 - r:
        return 1.0 - 0.5 * v * (1.0 - u) ** 2 / r
    return 0.5 * v * r + v * (u - r)


def _rot_about(axis, angle: float) -> np.ndarray:
    a = _unit(axis)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)


def door_rot(theta: float) -> np.ndarray:
    """(3,3) the leaf's rotation at opening angle ``theta`` (about -z: the free edge toward the robot)."""
    return _rotz(-theta)


def lever_rot(alpha: float) -> np.ndarray:
    """(3,3) the lever turned down by ``alpha`` (about the spindle axis -x, in the leaf's frame)."""
    return _rot_about((-1.0, 0.0, 0.0), alpha)


#: The left palm's orientation on the lever (door frame, closed door, lever at rest): fingers
#: toward the door (+x), the palm (the left hand's -y side) facing down, z along the bar.
PALM_ON_LEVER = np.column_stack([(1.0, 0.0, 0.0), (0.0, 0.0, 1.0), (0.0, -1.0, 0.0)])


def push_rot(theta: float) -> np.ndarray:
    """(3,3) the right palm's orientation pushing the leaf's far face at opening angle ``theta`` (door
    frame): fingers along the face toward the hinge, the palm (the right hand's +y side) on the leaf."""
    R = door_rot(theta)
    return np.column_stack([R @ (0.0, 1.0, 0.0), R @ (-1.0, 0.0, 0.0), (0.0, 0.0, 1.0)])


def closer_damping(tau0: float, rate: float, friction: float, time_s: float) -> float:
    """The damper coefficient [N*m*s/rad] with which the closer's spring moves an overdamped door
    from 90 to 12 degrees in ``time_s``: T / int dtheta / (tau0 + rate theta - friction)."""
    a = max(tau0 - friction, 1e-3)  # a friction at or above the closer's torque: the door barely closes
    integral = math.log((a + rate * CLOSER_TIME_FROM_RAD) / (a + rate * CLOSER_TIME_TO_RAD)) / rate
    return time_s / integral


def half_open_angle(width_m: float) -> float:
    """The door angle at which the leaf's free edge (its far-side corner) crosses the doorway's
    centre line: W cos(theta) + t sin(theta) = W / 2 (62.7 degrees for a 0.85 m leaf)."""
    A, B = width_m, DOOR_THICKNESS_M
    return math.atan2(B, A) + math.acos(0.5 * width_m / math.hypot(A, B))


def grip_along_lever(lever_length_m: float) -> float:
    """The left palm point's distance along the bar from the spindle: the hand block (centred 1 cm
    off the palm point along the palm's z, which points to the free edge) centred on the lever's
    free length beyond its neck."""
    return 0.5 * (lever_length_m + LEVER_NECK_M) + HAND_BLOCK_Z_OFFSET_M


# -- parameters ---------------------------------------------------------------------------------------

PARAMS = ParamTable("door", (
    uniform("door_width_m", "m", DOOR_WIDTH_RANGE_M, "the leaf's width (hinge to free edge)", bounds=(0.6, 1.2)),
    uniform("door_mass_kg", "kg", DOOR_MASS_RANGE_KG, "the leaf's mass", bounds=(1.0, None)),
    uniform("handle_height_m", "m", HANDLE_HEIGHT_RANGE_M, "the lever bar's axis above the floor", bounds=(0.6, 1.2)),
    uniform("lever_length_m", "m", LEVER_LENGTH_RANGE_M, "the lever's length from the spindle", bounds=(0.08, 0.2)),
    uniform("grasp_x_m", "m", GRASP_X_RANGE_M, "the left palm's grasp point ahead of the pelvis"),
    uniform("grasp_y_m", "m", GRASP_Y_RANGE_M, "the left palm's grasp point left of the pelvis"),
    uniform("lever_torque_rest_nm", "N·m", LEVER_TORQUE_REST_RANGE_NM, "the lever's return-spring torque at rest",
            bounds=(0.0, None)),
    uniform("lever_torque_stop_nm", "N·m", LEVER_TORQUE_STOP_RANGE_NM, "the lever's return-spring torque at its 45° stop",
            bounds=(0.0, None)),
    uniform("latch_release_rad", "rad", LATCH_RELEASE_RANGE_RAD, "lever angle past which the latch bolt is withdrawn",
            bounds=(0.0, LEVER_TRAVEL_RAD)),
    uniform("closer_torque_nm", "N·m", CLOSER_TORQUE_RANGE_NM, "the closer's closing torque at the closed position",
            bounds=(0.0, None)),
    uniform("closer_rate_nm_rad", "N·m/rad", CLOSER_RATE_RANGE_NM_RAD, "the closer's torque rise per radian of opening",
            bounds=(0.01, None)),
    uniform("closer_time_s", "s", CLOSER_TIME_RANGE_S, "the closer's time from 90° to 12° (sets its damper)",
            bounds=(0.1, None)),
    uniform("hinge_friction_nm", "N·m", HINGE_FRICTION_RANGE_NM, "dry friction torque of the hinges", bounds=(0.0, None)),
    uniform("handle_error_m", "m", HANDLE_ERROR_RANGE_M, "detector's error of the grasp point", bounds=(0.0, 0.2)),
    uniform("handle_error_azimuth_rad", "rad", (0.0, 2.0 * math.pi), "its direction: azimuth"),
    uniform("handle_error_up", "1", (-1.0, 1.0), "its direction: sine of the elevation", bounds=(-1.0, 1.0)),
    uniform("hinge_error_m", "m", HINGE_ERROR_RANGE_M, "detector's error of the hinge line, horizontal",
            bounds=(0.0, 0.3)),
    uniform("hinge_error_dir_rad", "rad", (0.0, 2.0 * math.pi), "its direction in the floor plane (from D's x)"),
    signed("width_error_m", "m", WIDTH_ERROR_RANGE_M, "detector's error of the leaf's width, either sign",
           bounds=(-0.2, 0.2)),
))


@dataclass(frozen=True)
class DoorParams:
    """The parameters of one trial (:data:`PARAMS`; ranges in the module docstring)."""

    seed: int
    door_width_m: float
    door_mass_kg: float
    handle_height_m: float
    lever_length_m: float
    grasp_x_m: float
    grasp_y_m: float
    lever_torque_rest_nm: float
    lever_torque_stop_nm: float
    latch_release_rad: float
    closer_torque_nm: float
    closer_rate_nm_rad: float
    closer_time_s: float
    hinge_friction_nm: float
    handle_error_m: float
    handle_error_azimuth_rad: float
    handle_error_up: float
    hinge_error_m: float
    hinge_error_dir_rad: float
    width_error_m: float

    @classmethod
    def draw(cls, seed: int, overrides: Mapping | None = None) -> DoorParams:
        """This seed's parameters (:data:`PARAMS`, in its order), ``overrides`` applied."""
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x444F4F52]))  # "DOOR"
        return cls(seed=int(seed), **PARAMS.draw(rng, overrides))

    def handle_error(self) -> np.ndarray:
        """(3,) the detector's error of the grasp point [m, door frame]."""
        c = math.sqrt(max(0.0, 1.0 - self.handle_error_up ** 2))
        a = self.handle_error_azimuth_rad
        return self.handle_error_m * np.array([c * math.cos(a), c * math.sin(a), self.handle_error_up])

    def hinge_error(self) -> np.ndarray:
        """(2,) the detector's error of the hinge line's position [m, door frame x, y]."""
        a = self.hinge_error_dir_rad
        return self.hinge_error_m * np.array([math.cos(a), math.sin(a)])

    @property
    def grip_along_m(self) -> float:
        return grip_along_lever(self.lever_length_m)

    @property
    def closer_damping_nms_rad(self) -> float:
        return closer_damping(self.closer_torque_nm, self.closer_rate_nm_rad, self.hinge_friction_nm, self.closer_time_s)

    @property
    def lever_stiffness_nm_rad(self) -> float:
        return max(1e-6, (self.lever_torque_stop_nm - self.lever_torque_rest_nm) / LEVER_TRAVEL_RAD)

    def as_dict(self) -> dict:
        d = asdict(self)
        d["closer_damping_nms_rad"] = self.closer_damping_nms_rad
        return d


# -- geometry in the door frame ---------------------------------------------------------------------------


@dataclass(frozen=True)
class DoorGeometry:
    """The door as someone believes it is (the truth, or the detector's estimate), door frame D:
    the hinge line's (x, y), the leaf's width, the handle's grasp point and spindle."""

    hinge_xy: np.ndarray
    width_m: float
    grasp: np.ndarray  # (3,) the palm point on the lever at rest, door closed
    spindle: np.ndarray  # (3,) a point on the spindle axis (the bar's plane)

    @classmethod
    def true(cls, p: DoorParams) -> DoorGeometry:
        W = p.door_width_m
        spindle = np.array([-LEVER_STANDOFF_M, -W + BACKSET_M, p.handle_height_m])
        grasp = spindle + np.array([-PALM_BEHIND_M, p.grip_along_m, PALM_ABOVE_M])
        return cls(np.zeros(2), W, grasp, spindle)

    @classmethod
    def estimated(cls, p: DoorParams) -> DoorGeometry:
        t = cls.true(p)
        grasp = t.grasp + p.handle_error()
        return cls(t.hinge_xy + p.hinge_error(), p.door_width_m + p.width_error_m, grasp, t.spindle + (grasp - t.grasp))

    def about_hinge(self, p: np.ndarray, dtheta: float) -> np.ndarray:
        """A point carried with the leaf by ``dtheta`` of opening about this hinge line."""
        c = np.array([self.hinge_xy[0], self.hinge_xy[1], 0.0])
        return c + door_rot(dtheta) @ (np.asarray(p, dtype=float) - c)

    def leaf_point(self, theta: float, x_leaf: float, s: float, z: float) -> np.ndarray:
        """The point ``x_leaf`` off the robot-side face (through the leaf: +), ``s`` from the hinge
        along the leaf, at height z, with the door open by ``theta``."""
        c = np.array([self.hinge_xy[0], self.hinge_xy[1], 0.0])
        return c + door_rot(theta) @ np.array([x_leaf, -s, 0.0]) + np.array([0.0, 0.0, z])

    def lever_turned(self, alpha: float) -> tuple[np.ndarray, np.ndarray]:
        """(palm point, palm rotation) on the lever turned by ``alpha``, door closed."""
        R = lever_rot(alpha)
        return self.spindle + R @ (self.grasp - self.spindle), R @ PALM_ON_LEVER


def robot_clearance(pelvis_xy, theta: float, width_m: float, body_radius_m: float = 0.17) -> float:
    """Smallest distance [m] between a disc of ``body_radius_m`` about the pelvis (the torso and
    legs, door frame (x, y)) and the leaf (a segment from the hinge at the origin, thickness
    included) open by ``theta``; negative = they overlap."""
    a = np.zeros(2)
    b = door_rot(theta)[:2, :2] @ np.array([0.0, -width_m])
    p = np.asarray(pelvis_xy, dtype=float)
    u = np.clip(float((p - a) @ (b - a)) / float((b - a) @ (b - a)), 0.0, 1.0)
    return float(np.linalg.norm(p - (a + u * (b - a)))) - body_radius_m - DOOR_THICKNESS_M


# -- the model ------------------------------------------------------------------------------------------------


class _Ids:
    def __init__(self, m):
        def get(kind, name):
            i = mujoco.mj_name2id(m, kind, name)
            if i < 0:
                raise TaskError("the model lacks a door scene element (build the backend with the door scene)", name)
            return i

        B, G, J, S = mujoco.mjtObj.mjOBJ_BODY, mujoco.mjtObj.mjOBJ_GEOM, mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_SITE
        self.frame = get(B, "door_frame")
        self.leaf_body = get(B, "door_leaf")
        self.lever_body = get(B, "door_lever")
        self.leaf = get(G, "door_leaf")
        self.walls = [get(G, n) for n in ("door_wall_left", "door_wall_right", "door_header")]
        self.stops = [get(G, n) for n in ("door_stop_left", "door_stop_right")]
        self.lever_geoms = {n: get(G, f"door_lever_{n}") for n in ("neck", "bar", "rose")}
        self.hinge = get(J, "door_hinge")
        self.lever = get(J, "door_lever_joint")
        self.hinge_q, self.hinge_v = int(m.jnt_qposadr[self.hinge]), int(m.jnt_dofadr[self.hinge])
        self.lever_q, self.lever_v = int(m.jnt_qposadr[self.lever]), int(m.jnt_dofadr[self.lever])
        self.grip = get(S, "door_grip")
        self.edge = get(S, "door_edge")
        self.palm = {h: get(S, f"{h}_palm") for h in ("left", "right")}
        self.grasp = get(mujoco.mjtObj.mjOBJ_EQUALITY, "door_grasp")
        robot_root = get(B, "pelvis")
        robot = np.zeros(m.nbody, dtype=bool)
        for b in range(m.nbody):
            robot[b] = m.body_rootid[b] == robot_root
        self.robot_geom = robot[m.geom_bodyid]
        self.push_hand_geom = m.geom_bodyid == int(m.site_bodyid[self.palm[PUSH_HAND]])
        self.frame_geom = np.zeros(m.ngeom, dtype=bool)
        self.frame_geom[self.walls] = True
        feet = [get(B, n) for n in ("left_ankle_roll_link", "right_ankle_roll_link")]
        self.foot_geoms = [np.flatnonzero((m.geom_bodyid == f) & (m.geom_type == mujoco.mjtGeom.mjGEOM_SPHERE)) for f in feet]
        torso = get(B, "torso_link")
        self.torso_geoms = np.flatnonzero((m.geom_bodyid == torso) & (m.geom_contype != 0))


class DoorInstance:
    """One door trial (module docstring). Built by :meth:`DoorTask.instance`."""

    scene_path: Path = SCENE_PATH
    duration_s: float = DURATION_S
    name = "door"

    def __init__(self, p: DoorParams):
        self.p = p
        self.params = p.as_dict()
        self.truth = DoorGeometry.true(p)
        self.est = DoorGeometry.estimated(p)
        self.cmd = DoorCommander(self)
        self._ids: _Ids | None = None
        self._reset_record()

    def _reset_record(self) -> None:
        self.stage = 0
        self.attached = False
        self.grasped = self.unlatched = self.stepped_back = self.swung_open = self.walked_through = False
        self.missed = self.lost = self.aborted = ""
        self._over_since: float | None = None
        self._bolt_was_out = True
        self.latch_limit: float | None = 0.0  # the latch's limit on the door angle (None: free)
        self.theta = self.theta_max = 0.0
        self.alpha = self.alpha_max = 0.0
        self.peak_force = self.peak_torque = 0.0
        self.push_max = self.contact_max = 0.0
        self.frame_contact = False
        self.back_max = 0.0
        self.t_walk_end: float | None = None
        self._wrench = np.zeros(6)
        self._c6 = np.zeros(6)
        self._success_t: float | None = None

    # -- set-up --------------------------------------------------------------------------------------
    def initial_q_motor(self) -> np.ndarray:
        """(29,) the stance with its default arms (hands beside the thighs)."""
        return _stance().copy()

    def setup(self, backend) -> None:
        """Build this trial's door and wall and place them so that the lever lies under the right
        palm's grasp point (``grasp_x_m``, ``grasp_y_m`` from the actual pelvis, ``handle_height_m``
        above the floor)."""
        m, d = backend.mj_model, backend.mj_data
        ids = self._ids = _Ids(m)
        p, W = self.p, self.p.door_width_m
        mujoco.mj_kinematics(m, d)
        pel = backend.root_body
        self.pelvis0 = d.xpos[pel].copy()
        R_pel = d.xmat[pel].reshape(3, 3)
        yaw = math.atan2(R_pel[1, 0], R_pel[0, 0])
        self.R_D = Rw = _rotz(yaw)
        grasp_pel = np.array([p.grasp_x_m, p.grasp_y_m, 0.0])
        origin_xy = self.pelvis0[:2] + (Rw @ grasp_pel)[:2] - (Rw @ np.array([*self.truth.grasp[:2], 0.0]))[:2]
        self.O_D = np.array([origin_xy[0], origin_xy[1], 0.0])
        m.body_pos[ids.frame] = self.O_D
        m.body_quat[ids.frame] = _quat_of_mat(Rw)
        # the wall around the doorway, the stop strips
        g = JAMB_GAP_M
        half_wall = np.array([0.5 * WALL_THICKNESS_M, 0.5 * WALL_SEGMENT_M, 0.5 * WALL_HEIGHT_M])
        for geom, y in ((ids.walls[0], g + 0.5 * WALL_SEGMENT_M), (ids.walls[1], -W - g - 0.5 * WALL_SEGMENT_M)):
            _set_box_geom(m, geom, half_wall)
            m.geom_pos[geom] = (0.5 * WALL_THICKNESS_M, y, 0.5 * WALL_HEIGHT_M)
        hh = 0.5 * (WALL_HEIGHT_M - HEADER_BOTTOM_M)
        _set_box_geom(m, ids.walls[2], np.array([0.5 * WALL_THICKNESS_M, 0.5 * W + g, hh]))
        m.geom_pos[ids.walls[2]] = (0.5 * WALL_THICKNESS_M, -0.5 * W, HEADER_BOTTOM_M + hh)
        m.geom_pos[ids.stops[0]] = (DOOR_THICKNESS_M + 0.0075, 0.006, 1.0)
        m.geom_pos[ids.stops[1]] = (DOOR_THICKNESS_M + 0.0075, -W - 0.006, 1.0)
        # the leaf
        t, H = DOOR_THICKNESS_M, DOOR_HEIGHT_M
        centre = np.array([0.5 * t, -0.5 * W, DOOR_UNDERCUT_M + 0.5 * H])
        _set_box_geom(m, ids.leaf, np.array([0.5 * t, 0.5 * W, 0.5 * H]))
        m.geom_pos[ids.leaf] = centre
        M = p.door_mass_kg
        m.body_mass[ids.leaf_body] = M
        m.body_ipos[ids.leaf_body] = centre
        m.body_iquat[ids.leaf_body] = (1.0, 0.0, 0.0, 0.0)
        m.body_inertia[ids.leaf_body] = (M * (W * W + H * H) / 12.0, M * (t * t + H * H) / 12.0, M * (W * W + t * t) / 12.0)
        m.site_pos[ids.edge] = (0.5 * t, -W, DOOR_UNDERCUT_M + 0.5 * H)
        # the hinge: friction, the closer's spring (preloaded: tau = tau0 + k theta), the floor stop
        m.dof_frictionloss[ids.hinge_v] = p.hinge_friction_nm
        m.jnt_stiffness[ids.hinge] = p.closer_rate_nm_rad
        m.qpos_spring[ids.hinge_q] = -p.closer_torque_nm / p.closer_rate_nm_rad
        self.damping_close = p.closer_damping_nms_rad
        self.damping_open = CLOSER_OPENING_DAMPING_FRACTION * self.damping_close
        m.dof_damping[ids.hinge_v] = self.damping_close
        self.play_rad = LATCH_PLAY_M / W
        self.clear_rad = LATCH_CLEAR_M / W
        self.half_open_rad = half_open_angle(W)
        m.jnt_range[ids.hinge] = (0.0, self.play_rad)
        # the lever
        L = p.lever_length_m
        m.body_pos[ids.lever_body] = self.truth.spindle
        m.geom_pos[ids.lever_geoms["bar"]] = (0.0, 0.5 * L, 0.0)
        m.geom_size[ids.lever_geoms["bar"], 1] = 0.5 * L
        m.geom_rbound[ids.lever_geoms["bar"]] = 0.5 * L + LEVER_RADIUS_M
        m.body_mass[ids.lever_body] = LEVER_MASS_KG
        m.body_ipos[ids.lever_body] = (0.01, 0.4 * L, 0.0)
        ml = LEVER_MASS_KG
        m.body_inertia[ids.lever_body] = (ml * L * L / 12.0 + 1e-5, 2e-5, ml * L * L / 12.0 + 1e-5)
        m.jnt_range[ids.lever] = (0.0, LEVER_TRAVEL_RAD)  # the rose's stops
        k_l = p.lever_stiffness_nm_rad
        m.jnt_stiffness[ids.lever] = k_l
        m.qpos_spring[ids.lever_q] = -p.lever_torque_rest_nm / k_l
        m.site_pos[ids.grip] = self.truth.grasp - self.truth.spindle
        m.site_quat[ids.grip] = _quat_of_mat(PALM_ON_LEVER)
        mujoco.mj_setConst(m, mujoco.MjData(m))  # inverse weights for the new masses (scratch data)
        d.qpos[ids.hinge_q] = 0.0
        d.qpos[ids.lever_q] = 0.0
        d.qvel[[ids.hinge_v, ids.lever_v]] = 0.0
        d.eq_active[ids.grasp] = 0
        self._reset_record()
        self.cmd = DoorCommander(self)  # its observations start afresh
        self.base0 = self.pelvis_door(backend)
        mujoco.mj_forward(m, d)

    def _need(self) -> _Ids:
        if self._ids is None:
            raise TaskError("call setup(backend) first")
        return self._ids

    # -- frames and observations ------------------------------------------------------------------------
    def to_door(self, x_world) -> np.ndarray:
        return self.R_D.T @ (np.asarray(x_world, dtype=float) - self.O_D)

    def from_door(self, x_door) -> np.ndarray:
        return self.O_D + self.R_D @ np.asarray(x_door, dtype=float)

    def pelvis_frame(self, backend) -> tuple[np.ndarray, np.ndarray]:
        """(R, p) of the pelvis (world), as the kernel's contracts read the ``pelvis`` frame."""
        d = backend.mj_data
        pel = backend.root_body
        return d.xmat[pel].reshape(3, 3).copy(), d.xpos[pel].copy()

    def pelvis_door(self, backend) -> np.ndarray:
        """(3,) the pelvis in the door frame."""
        return self.to_door(backend.mj_data.xpos[backend.root_body])

    def palm_door(self, backend, hand: str) -> tuple[np.ndarray, np.ndarray]:
        """(position, rotation) of a palm in the door frame."""
        ids = self._need()
        d = backend.mj_data
        s = ids.palm[hand]
        return self.to_door(d.site_xpos[s]), self.R_D.T @ d.site_xmat[s].reshape(3, 3)

    def door_angle(self, backend) -> float:
        return float(backend.mj_data.qpos[self._need().hinge_q])

    def lever_angle(self, backend) -> float:
        return float(backend.mj_data.qpos[self._need().lever_q])

    # -- the hand ------------------------------------------------------------------------------------------
    def grasp_error(self, backend) -> tuple[float, float]:
        """(distance [m], angle [rad]) of the left palm from the lever's grasp pose now."""
        ids = self._need()
        d = backend.mj_data
        lb = ids.lever_body
        R_l = d.xmat[lb].reshape(3, 3)
        target = d.xpos[lb] + R_l @ (self.truth.grasp - self.truth.spindle)
        R_t = R_l @ PALM_ON_LEVER
        s = ids.palm[HAND]
        dist = float(np.linalg.norm(d.site_xpos[s] - target))
        Rr = R_t.T @ d.site_xmat[s].reshape(3, 3)
        ang = math.acos(max(-1.0, min(1.0, 0.5 * (float(np.trace(Rr)) - 1.0))))
        return dist, ang

    def close_hand(self, backend, t_s: float) -> bool:
        """Close the left hand on the lever if the palm is within the capture envelope: the grip
        site is put where the palm is (relative to the lever) and the weld activated. False (and
        the grasp recorded as missed) otherwise."""
        ids = self._need()
        m, d = backend.mj_model, backend.mj_data
        dist, ang = self.grasp_error(backend)
        if dist > GRASP_CAPTURE_M or ang > GRASP_CAPTURE_RAD:
            self.missed = (f"grasp missed at t={t_s:.3f} s: the palm was {100 * dist:.1f} cm and {math.degrees(ang):.0f}° "
                           f"from the lever's grasp pose (the hand closes within {100 * GRASP_CAPTURE_M:g} cm and "
                           f"{math.degrees(GRASP_CAPTURE_RAD):g}°)")
            return False
        lb = ids.lever_body
        R_l = d.xmat[lb].reshape(3, 3)
        s = ids.palm[HAND]
        m.site_pos[ids.grip] = R_l.T @ (d.site_xpos[s] - d.xpos[lb])
        m.site_quat[ids.grip] = _quat_of_mat(R_l.T @ d.site_xmat[s].reshape(3, 3))
        d.eq_active[ids.grasp] = 1
        self.attached = self.grasped = True
        self._over_since = None
        return True

    def open_hand(self, backend) -> None:
        """The commander opens the hand (not a grasp loss)."""
        ids = self._need()
        backend.mj_data.eq_active[ids.grasp] = 0
        self.attached = False

    def grasp_wrench(self, backend) -> np.ndarray:
        """(6,) the left palm's robot-on-environment wrench through the grasp weld over the last
        physics step [N, N*m], world frame, torque about the palm point (0 when not holding)."""
        ids = self._need()
        return backend.truth.attachment_wrench(backend.mj_data, (ids.grasp,), ids.palm[HAND], np.zeros(6))

    def _check_grasp(self, backend, t_s: float) -> None:
        ids = self._ids
        d = backend.mj_data
        if not d.eq_active[ids.grasp]:
            self.attached = False
            if not self.lost:
                self.lost = f"grasp lost: the attachment was released at t={t_s:.3f} s"
            return
        w = self._wrench = self.grasp_wrench(backend)
        f, tq = w[:3], w[3:]
        bar = d.xmat[ids.lever_body].reshape(3, 3)[:, 1]  # the bar's direction (the lever body's y)
        fa = abs(float(f @ bar))
        fx = math.sqrt(max(0.0, float(f @ f) - fa * fa))
        tn = float(np.linalg.norm(tq))
        self.peak_force = max(self.peak_force, float(np.linalg.norm(f)))
        self.peak_torque = max(self.peak_torque, tn)
        over = []
        if fa > GRASP_BREAK_ALONG_N:
            over.append(f"force along the lever {fa:.1f} N > {GRASP_BREAK_ALONG_N:g} N")
        if fx > GRASP_BREAK_ACROSS_N:
            over.append(f"force across the lever {fx:.1f} N > {GRASP_BREAK_ACROSS_N:g} N")
        if tn > GRASP_BREAK_TORQUE_NM:
            over.append(f"torque {tn:.2f} N·m > {GRASP_BREAK_TORQUE_NM:g} N·m")
        if not over:
            self._over_since = None
            return
        if self._over_since is None:
            self._over_since = t_s
        if t_s - self._over_since >= GRASP_BREAK_HOLD_S - 1e-9:
            d.eq_active[ids.grasp] = 0
            self.attached = False
            self.lost = f"grasp lost at t={t_s:.3f} s: " + "; ".join(over) + f" for {1000 * (t_s - self._over_since):.0f} ms"

    # -- per tick -------------------------------------------------------------------------------------------
    def update(self, backend, t_s: float) -> None:
        """500 Hz: the latch, the closer's damper, the grasp, contacts, the passage."""
        ids = self._need()
        m, d = backend.mj_model, backend.mj_data
        theta, alpha = float(d.qpos[ids.hinge_q]), float(d.qpos[ids.lever_q])
        self.theta, self.alpha = theta, alpha
        self.theta_max = max(self.theta_max, theta)
        self.alpha_max = max(self.alpha_max, alpha)
        # the closer's damper acts on closing; its check valve lets the oil by on opening
        m.dof_damping[ids.hinge_v] = self.damping_close if d.qvel[ids.hinge_v] < 0.0 else self.damping_open
        self._latch(theta, alpha)
        m.jnt_range[ids.hinge, 1] = DOOR_OPEN_MAX_RAD if self.latch_limit is None else self.latch_limit
        if self.attached:
            self._check_grasp(backend, float(t_s))
        self._contacts(backend)
        back = float(self.base0[0] - self.pelvis_door(backend)[0])
        self.back_max = max(self.back_max, back)
        if self.stage >= 6 and not self.walked_through and self.through(backend):
            self.walked_through = True
            self._success_t = float(t_s)

    def _latch(self, theta: float, alpha: float) -> None:
        """The latch (module docstring): ``latch_limit`` is the largest door angle the bolt allows."""
        bolt_out = alpha < self.p.latch_release_rad
        if not bolt_out:
            self.latch_limit = None
            if theta >= self.clear_rad:
                self.unlatched = True
        elif self.latch_limit is None:
            if theta <= self.play_rad:
                self.latch_limit = self.play_rad  # shut: the bolt snapped into the strike over its bevel
            elif theta < self.clear_rad and not self._bolt_was_out:
                self.latch_limit = theta  # the bolt sprang out within the strike's reach: it caught the lip
        else:
            self.latch_limit = max(self.play_rad, min(self.latch_limit, theta))
        self._bolt_was_out = bolt_out

    @property
    def latched(self) -> bool:
        return self.latch_limit is not None

    def _contacts(self, backend) -> None:
        ids = self._ids
        m, d = backend.mj_model, backend.mj_data
        n = d.ncon
        if n == 0:
            return
        geoms = d.contact.geom[:n]
        leaf, rg = ids.leaf, ids.robot_geom
        g1, g2 = geoms[:, 0], geoms[:, 1]
        frame = ids.frame_geom
        if np.any((frame[g1] & rg[g2]) | (frame[g2] & rg[g1])):
            self.frame_contact = True
        mine = np.flatnonzero(((g1 == leaf) & rg[g2]) | ((g2 == leaf) & rg[g1]))
        if mine.size == 0:
            return
        push = other = 0.0
        for i in mine:
            mujoco.mj_contactForce(m, d, int(i), self._c6)
            g = int(g2[i]) if int(g1[i]) == leaf else int(g1[i])
            if ids.push_hand_geom[g]:
                push += self._c6[0]
            else:
                other += self._c6[0]
        self.push_max = max(self.push_max, push)
        self.contact_max = max(self.contact_max, other)

    def through(self, backend) -> bool:
        """Both feet's contact spheres and the torso's collision geoms entirely past the wall's far
        face by the margin (door frame x > wall thickness + 2 cm)."""
        ids = self._need()
        m, d = backend.mj_model, backend.mj_data
        limit = WALL_THICKNESS_M + PASS_MARGIN_M
        for gs in ids.foot_geoms:
            for g in gs:
                if self.to_door(d.geom_xpos[g])[0] - m.geom_size[g, 0] <= limit:
                    return False
        for g in ids.torso_geoms:
            if _geom_min_x_door(m, d, g, self.R_D) - float(self.R_D[:, 0] @ self.O_D) <= limit:
                return False
        return True

    def robot_fell(self, backend) -> str:
        d = backend.mj_data
        pel = backend.root_body
        pz = float(d.xpos[pel][2])
        tilt = math.acos(max(-1.0, min(1.0, float(d.xmat[pel][8]))))
        if pz < PELVIS_MIN_HEIGHT_M or tilt > PELVIS_MAX_TILT_RAD:
            return f"the robot fell (pelvis at {pz:.2f} m, tilted {tilt:.2f} rad)"
        return ""

    @staticmethod
    def diverged(backend) -> bool:
        d = backend.mj_data
        return not (np.all(np.isfinite(d.qpos)) and d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number == 0)

    # -- stages ------------------------------------------------------------------------------------------
    def _base_now(self, backend, t_s: float) -> tuple[np.ndarray, float]:
        """The tracker's commanded base pose now (position, yaw): where a new base path starts."""
        from kpid.backend.tracker import yaw_of_quat

        pos, quat = backend.tracker.path.pose(t_s)
        return np.asarray(pos, dtype=float).copy(), float(yaw_of_quat(quat))

    def _set_base(self, backend, t_s: float, plan: list[tuple[float, np.ndarray]]) -> None:
        """Base path keyframes from the commanded pose now, displaced by ``plan`` [(t from now [s],
        (dx, dy) or (dx, dy, dz) in the door frame)]."""
        pos, yaw = self._base_now(backend, t_s)
        keys = [(float(t_s), tuple(pos), yaw)]
        for dt, dxy in plan:
            dw = self.R_D @ np.array([dxy[0], dxy[1], dxy[2] if len(dxy) > 2 else 0.0])
            keys.append((float(t_s + dt), tuple(pos + dw), yaw))
        backend.set_base_path(keys)

    def contract(self, backend):
        self.stage = 1
        return self.cmd.approach(backend)

    def revise(self, backend, t_s: float):
        """The next stage once the previous contract has ended, or None (the trial's stages are over
        or it cannot go on)."""
        if self.lost or self.missed or self.aborted:
            return None
        s = self.stage
        if s == 1:
            if not self.close_hand(backend, t_s):
                return None
            self.stage = 2
            return self.cmd.unlatch(backend)
        if s == 2:
            if not self.unlatched:
                self.aborted = (f"the door did not unlatch: the lever turned at most {math.degrees(self.alpha_max):.1f}° "
                                f"(the bolt withdraws past {math.degrees(self.p.latch_release_rad):.1f}°), the door "
                                f"opened at most {math.degrees(self.theta_max):.2f}°")
                return None
            self.stage = 3
            c, plan = self.cmd.pull(backend)
            self._set_base(backend, t_s, plan)
            return c
        if s == 3:
            self.stepped_back = (self.attached and self.theta >= STEPPED_BACK_DOOR_RAD
                                 and self.base0[0] - self.pelvis_door(backend)[0] >= STEPPED_BACK_M)
            self.stage = 4
            return self.cmd.reach_around(backend)
        if s == 4:
            self.stage = 5
            c, plan = self.cmd.swing(backend)
            self.open_hand(backend)
            self._set_base(backend, t_s, plan)
            return c
        if s == 5:
            self.swung_open = self.theta >= self.half_open_rad
            self.stage = 6
            c, plan = self.cmd.hold(backend)
            self._set_base(backend, t_s, plan)
            return c
        if s == 6:
            self.stage = 7
            c, plan = self.cmd.walk_in(backend)
            self._set_base(backend, t_s, plan)
            return c
        if s == 7:
            self.stage = 8
            c, plan = self.cmd.walk(backend)
            self._set_base(backend, t_s, plan)
            self.t_walk_end = float(t_s + plan[-1][0])
            return c
        return None

    # -- status ------------------------------------------------------------------------------------------
    def status(self, backend, t_s: float) -> TaskStatus:
        self._need()
        flags = (self.grasped, self.unlatched, self.stepped_back, self.swung_open, self.walked_through)
        stages = sum(int(x) for x in flags)
        success = self.walked_through
        reason, failed = "", False
        if success:
            reason = f"both feet and the torso passed the doorway at t={self._success_t:.3f} s"
        elif self.diverged(backend):
            failed, reason = True, "the simulation diverged"
        elif self.missed:
            failed, reason = True, self.missed
        elif self.lost:
            failed, reason = True, self.lost
        elif self.aborted:
            failed, reason = True, self.aborted
        else:
            fell = self.robot_fell(backend)
            if fell:
                failed, reason = True, fell
            elif self.t_walk_end is not None and t_s > self.t_walk_end + WALK_GRACE_S:
                x = self.pelvis_door(backend)[0]
                failed, reason = True, (f"the walk ended and the robot is not through the doorway (pelvis {x:.2f} m "
                                        f"from the wall's face; the door open {math.degrees(self.theta):.0f}°)")
        pd = self.pelvis_door(backend)
        metrics = {
            "stages_completed": stages,
            "grasped": bool(self.grasped),
            "unlatched": bool(self.unlatched),
            "stepped_back": bool(self.stepped_back),
            "swung_open": bool(self.swung_open),
            "walked_through": bool(self.walked_through),
            "door_angle_deg": math.degrees(self.theta),
            "door_angle_max_deg": math.degrees(self.theta_max),
            "lever_angle_max_deg": math.degrees(self.alpha_max),
            "latched": bool(self.latched),
            "grasp_attached": bool(self.attached),
            "grasp_lost": int(bool(self.lost)),
            "grasp_lost_reason": self.lost,
            "peak_handle_force_n": self.peak_force,
            "peak_handle_torque_nm": self.peak_torque,
            "push_force_max_n": self.push_max,
            "door_robot_contact_max_n": self.contact_max,
            "frame_contact": bool(self.frame_contact),
            "base_back_max_m": self.back_max,
            "pelvis_x_door_m": float(pd[0]),
            "pelvis_y_door_m": float(pd[1]),
        }
        return TaskStatus(progress=stages / N_STAGES, success=success, failed=failed, reason=reason, metrics=metrics)


def _geom_min_x_door(m, d, g: int, R_D: np.ndarray) -> float:
    """The smallest coordinate along the door frame's x (world-projected, before subtracting the
    origin) of a box or sphere geom."""
    ax = R_D[:, 0]
    c = float(ax @ d.geom_xpos[g])
    if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE:
        return c - float(m.geom_size[g, 0])
    if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
        R = d.geom_xmat[g].reshape(3, 3)
        return c - float(np.abs(R.T @ ax) @ m.geom_size[g])
    return c - float(m.geom_rbound[g])


class DoorCommander:
    """The scripted agent's contracts (module docstring, "The stages"): every motion in the pelvis
    frame, planned in the door frame from the detector's estimates and fresh observations."""

    def __init__(self, inst: DoorInstance):
        self.inst = inst
        self.p = inst.p
        self.est = inst.est
        self._theta_seen = 0.0

    # -- helpers -------------------------------------------------------------------------------------
    def _frame(self, backend):
        """(R_pd, p_pd): the pelvis's rotation and position in the door frame now."""
        R, p = self.inst.pelvis_frame(backend)
        return self.inst.R_D.T @ R, self.inst.to_door(p)

    @staticmethod
    def _quat(R) -> tuple[float, ...]:
        from kpid.kernel.so3 import matrix_to_quat_wxyz

        return tuple(float(v) for v in matrix_to_quat_wxyz(np.asarray(R, dtype=float)))

    @staticmethod
    def _pel(frame, x_door, shift=(0.0, 0.0)) -> tuple[float, ...]:
        """A door-frame point in the pelvis frame, the pelvis displaced by ``shift`` (door x, y)."""
        R_pd, p_pd = frame
        return tuple(float(v) for v in R_pd.T @ (np.asarray(x_door, dtype=float) - p_pd - np.array([shift[0], shift[1], 0.0])))

    def _rot(self, frame, R_door) -> tuple[float, ...]:
        return self._quat(frame[0].T @ R_door)

    def _contract(self, stage: str, motions: dict, specs: list, duration_s: float | None, desc: str):
        from kpid.wire import Contract, HandMotions, check_contract

        c = Contract(id=f"door-{self.p.seed}-{stage}", description=desc, motions=HandMotions(**motions), specs=specs,
                     duration_s=duration_s, timeout_s=max(10.0, 3.0 * (duration_s or 5.0)))
        return check_contract(c)

    @staticmethod
    def _specs(hand: str, trans: list, rot: list) -> list:
        """Specs for ``hand``: ``trans`` [(name, direction, requirement[, force range])] and ``rot``
        [(name, axis in the palm frame, requirement)], every one on the gain channel."""
        from kpid.wire import AxisDirection, Spec

        out = []
        for name, direction, req, *fr in trans:
            out.append(Spec(name=name, hand=hand, direction=direction, requirement=req, channels=["gain"],
                            force_range=fr[0] if fr else (None, None)))
        for name, axis, req in rot:
            out.append(Spec(name=name, hand=hand, direction=AxisDirection(axis=axis, frame=f"{hand}_palm"),
                            requirement=req, channels=["gain"], space="rotational"))
        return out

    @staticmethod
    def _open_specs(lever: str) -> list:
        """The opening specs of the hand on the lever: compliant along the pelvis's x, y and z (the
        paper's "compliant requirements in all directions for opening") and about the palm's y
        and z; about the lever's axis (the palm's x) ``lever``."""
        from kpid.wire import AxisDirection

        return DoorCommander._specs(HAND, [(f"open_{a}", AxisDirection(axis=v, frame="pelvis"), "compliant")
                                           for a, v in (("x", (1.0, 0.0, 0.0)), ("y", (0.0, 1.0, 0.0)), ("z", (0.0, 0.0, 1.0)))],
                                    [("lever_turn", (1.0, 0.0, 0.0), lever), ("wrist_y", (0.0, 1.0, 0.0), "compliant"),
                                     ("wrist_z", (0.0, 0.0, 1.0), "compliant")])

    @staticmethod
    def _waypoints(pts: list):
        from kpid.wire import Waypoint, WaypointsMotion

        return WaypointsMotion(frame="pelvis", waypoints=[Waypoint(pos_m=p, quat_wxyz=q, time_s=float(t)) for p, q, t in pts])

    def theta_obs(self, backend) -> float:
        """The door's angle as the commander observes it: the left palm's yaw while it holds the
        lever (the bar's spindle axis is the leaf's normal), else the last such observation."""
        if self.inst.attached:
            _p, R = self.inst.palm_door(backend, HAND)
            self._theta_seen = -math.atan2(R[1, 0], R[0, 0])
        return self._theta_seen

    def lever_obs(self, backend, theta: float) -> float:
        """The lever's angle as the commander observes it: the left palm's roll about the lever's
        axis relative to its grasp orientation (the door at ``theta``)."""
        _p, R = self.inst.palm_door(backend, HAND)
        M = (door_rot(theta) @ PALM_ON_LEVER).T @ R
        return -math.atan2(M[2, 1], M[1, 1])

    # -- stage 1 ---------------------------------------------------------------------------------------
    def approach(self, backend):
        """The left palm to the pre-grasp point behind and above the estimated grasp point, then onto it."""
        fr = self._frame(backend)
        g = self.est.grasp
        q = self._rot(fr, PALM_ON_LEVER)
        pre = g + np.array([-PREGRASP_BACK_M, 0.0, PREGRASP_UP_M])
        motion = self._waypoints([(self._pel(fr, pre), q, PREGRASP_AT_S), (self._pel(fr, g), q, APPROACH_S)])
        return self._contract("grasp", {HAND: motion}, [], None,
                              "Bring the left hand to the door's lever handle: palm down on the bar, fingers toward the door, "
                              "approaching from behind and above.")

    # -- stage 2 ---------------------------------------------------------------------------------------
    def unlatch(self, backend):
        """Turn the lever 45° about the estimated spindle, then pull the door 3° open about the
        estimated hinge, the lever held down."""
        from kpid.wire import TangentDirection, TangentNormalDirection

        fr = self._frame(backend)
        palm, R_palm = self.inst.palm_door(backend, HAND)
        S = self.est.spindle
        pts = []
        n = 5
        for k in range(1, n + 1):
            R = lever_rot(LEVER_TRAVEL_RAD * _smooth(k / n))
            pts.append((self._pel(fr, S + R @ (palm - S)), self._rot(fr, R @ R_palm), LEVER_TURN_S * k / n))
        p1, R1 = S + lever_rot(LEVER_TRAVEL_RAD) @ (palm - S), lever_rot(LEVER_TRAVEL_RAD) @ R_palm
        for k in range(1, 4):
            dth = AJAR_RAD * _smooth(k / 3)
            pts.append((self._pel(fr, self.est.about_hinge(p1, dth)), self._rot(fr, door_rot(dth) @ R1),
                        LEVER_TURN_S + AJAR_S * k / 3))
        specs = self._specs(HAND, [("lever_path", TangentDirection(), "tracking"),
                                   ("lever_across", TangentNormalDirection(), "compliant")],
                            [("lever_turn", (1.0, 0.0, 0.0), "tracking"), ("wrist_y", (0.0, 1.0, 0.0), "compliant"),
                             ("wrist_z", (0.0, 0.0, 1.0), "compliant")])
        return self._contract("unlatch", {HAND: self._waypoints(pts)}, specs, UNLATCH_STAGE_S,
                              "Turn the lever handle down 45 degrees to release the latch (track the rotation about the lever's "
                              "axis), then, the handle held down, pull the door a few centimetres open.")

    # -- stage 3 ---------------------------------------------------------------------------------------
    def pull(self, backend):
        """The hand pulls the door along the estimated arc to 50° (letting the lever return over
        the first 40 % of it: the door is off the strike) while the body steps back: the palm's
        pelvis-frame path from where it is to :data:`PULL_HAND_END_PELVIS`, the body path what puts
        the pelvis there. Returns (contract, base plan)."""
        fr = self._frame(backend)
        R_pd, p_pd = fr
        palm, R_palm = self.inst.palm_door(backend, HAND)
        th0 = self.theta_obs(backend)
        a0 = self.lever_obs(backend, th0)
        o_p = np.array([-PALM_BEHIND_M, PALM_ABOVE_M, -self.p.grip_along_m])  # the palm from the spindle, palm frame
        spindle = palm - R_palm @ o_p
        axis = door_rot(th0) @ np.array([-1.0, 0.0, 0.0])
        hand0 = R_pd.T @ (palm - p_pd)
        end = np.array([PULL_HAND_END_PELVIS[0], PULL_HAND_END_PELVIS[1], hand0[2]])
        pts, plan = [], []
        for k in range(1, N_PATH + 1):
            u = _smooth(k / N_PATH)
            dth = max(0.0, PULL_RAD - th0) * u
            R = door_rot(dth) @ _rot_about(axis, -a0 * _smooth(min(1.0, k / (LEVER_RETURN_FRACTION * N_PATH)))) @ R_palm
            x = self.est.about_hinge(spindle, dth) + R @ o_p
            hand = hand0 + u * (end - hand0)
            shift = (x - R_pd @ hand - p_pd)[:2]
            t = PULL_S * k / N_PATH
            pts.append((self._pel(fr, x, shift), self._rot(fr, R), t))
            plan.append((t, shift))
        c = self._contract("pull", {HAND: self._waypoints(pts)}, self._open_specs("tracking"), PULL_STAGE_S,
                           "Step back while pulling the door open to about 50 degrees with the handle: the hand reaches left as "
                           "the body steps back; compliant in all directions (the hinge is only estimated); the handle "
                           "returns once the door is off the latch.")
        return c, plan

    # -- stage 4 ---------------------------------------------------------------------------------------
    def _push_point(self, theta: float, off: float, z: float, s: float | None = None) -> np.ndarray:
        """The right palm point with its palm ``off`` off the far face (negative: the reference
        pressed into it), ``s`` from the estimated hinge along the leaf (default
        :data:`PUSH_IN_FROM_EDGE_M` in from the estimated free edge)."""
        s = self.est.width_m - PUSH_IN_FROM_EDGE_M if s is None else s
        return self.est.leaf_point(theta, DOOR_THICKNESS_M + PALM_SURFACE_M + off, s, z)

    def reach_around(self, backend):
        """The right hand round the door's (estimated) free edge to 2 cm off its far face; the left
        hand holds the door."""
        from kpid.wire import HoldMotion

        fr = self._frame(backend)
        th = self.theta_obs(backend)
        z = float(fr[1][2]) + PUSH_HEIGHT_ABOVE_PELVIS_M
        Rq = self._rot(fr, push_rot(th))
        beyond = self.est.leaf_point(th, DOOR_THICKNESS_M + PALM_SURFACE_M + REACH_OUT_M, self.est.width_m + REACH_BEYOND_M, z)
        motion = self._waypoints([(REACH_LIFT_PELVIS, Rq, REACH_S[0]), (self._pel(fr, beyond), Rq, REACH_S[1]),
                                  (self._pel(fr, self._push_point(th, REACH_GAP_M, z)), Rq, REACH_S[2])])
        return self._contract("reach", {PUSH_HAND: motion, HAND: HoldMotion(frame="pelvis")}, self._open_specs("compliant"),
                              REACH_STAGE_S, "Hold the door with the left hand; bring the right hand round the door's free edge to just "
                              "off the far side of the door, the palm toward it.")

    def swing(self, backend):
        """The left hand lets go (the task opens it), backs off the lever and tucks in; the right
        palm presses the far face and sweeps it along the estimated arc to 75° while the body backs
        into the doorway's line, outside the leaf's swing. Returns (contract, base plan)."""
        from kpid.wire import AxisDirection, PlaneTangentDirection

        fr = self._frame(backend)
        p_pd = fr[1]
        th0 = self.theta_obs(backend)  # the left hand still holds the lever: a fresh observation
        z = float(p_pd[2]) + PUSH_HEIGHT_ABOVE_PELVIS_M
        hx, hy = self.est.hinge_xy
        W = self.est.width_m
        y_end = hy - 0.5 * W + SWING_BODY_LEFT_M
        x_end = hx - math.sqrt(max(0.0, (W + SWING_BODY_CLEAR_M) ** 2 - (y_end - hy) ** 2))
        # the body on an arc about the estimated hinge: its distance from it and its bearing
        # interpolated from where it is to the goal, so it never comes closer to the leaf's swing
        r0, b0 = math.hypot(p_pd[0] - hx, p_pd[1] - hy), math.atan2(p_pd[1] - hy, p_pd[0] - hx)
        r1, b1 = math.hypot(x_end - hx, y_end - hy), math.atan2(y_end - hy, x_end - hx)
        r1 = max(r1, r0)
        pts = [(self._pel(fr, self._push_point(th0, -PUSH_DEPTH_M, z)), self._rot(fr, push_rot(th0)), PRESS_S)]
        plan = [(PRESS_S, np.zeros(2))]
        for k in range(1, N_PATH + 1):
            u = _smooth(k / N_PATH)
            th = th0 + max(0.0, SWING_RAD - th0) * u
            r, b = r0 + u * (r1 - r0), b0 + u * (b1 - b0)
            shift = np.array([hx + r * math.cos(b), hy + r * math.sin(b)]) - p_pd[:2]
            t = PRESS_S + SWING_S * k / N_PATH
            pts.append((self._pel(fr, self._push_point(th, -PUSH_DEPTH_M, z), shift), self._rot(fr, push_rot(th)), t))
            plan.append((t, shift))
        palm, R_palm = self.inst.palm_door(backend, HAND)
        away = palm + np.asarray(BACK_OFF_M)
        left = self._waypoints([(self._pel(fr, away), self._rot(fr, R_palm), BACK_OFF_S),
                                (TUCK[HAND], self._tuck_quat(HAND), BACK_OFF_S + TUCK_S)])
        specs = self._specs(PUSH_HAND, [("push", AxisDirection(axis=(0.0, 1.0, 0.0), frame=f"{PUSH_HAND}_palm"), "constrained",
                                         PUSH_FORCE_RANGE_N),
                                        ("slide", PlaneTangentDirection(normal=(0.0, 1.0, 0.0), frame=f"{PUSH_HAND}_palm"),
                                         "compliant")],
                            [("wrist_x", (1.0, 0.0, 0.0), "compliant"), ("wrist_y", (0.0, 1.0, 0.0), "compliant"),
                             ("wrist_z", (0.0, 0.0, 1.0), "compliant")])
        c = self._contract("swing", {PUSH_HAND: self._waypoints(pts), HAND: left}, specs, SWING_STAGE_S,
                           f"Let go of the handle and tuck the left hand in; push the far side of the door with the right palm "
                           f"({PUSH_FORCE_RANGE_N[0]:g}-{PUSH_FORCE_RANGE_N[1]:g} N) and swing it open to about 75 degrees while "
                           f"stepping back into the doorway's line, out of the door's swing.")
        return c, plan

    # -- stages 6 and 7: walking through ----------------------------------------------------------------
    @staticmethod
    def _tuck_quat(hand: str) -> tuple[float, ...]:
        """The palm in front of the hip, fingers forward, palm facing in: the pelvis frame's axes."""
        return (1.0, 0.0, 0.0, 0.0)

    def _face_point(self, hand: str, theta: float, off: float, s: float, z: float) -> np.ndarray:
        """A hand's point with its pushing side (the right palm, the back of the left hand) ``off`` off
        the estimated far face (negative: pressed into it), ``s`` from the estimated hinge, at height z."""
        side = PALM_SURFACE_M if hand == PUSH_HAND else HAND_BACK_M
        return self.est.leaf_point(theta, DOOR_THICKNESS_M + side + off, s, z)

    def _push_specs(self, hand: str) -> list:
        """A push on the door's far face: *constrained* to :data:`PUSH_FORCE_RANGE_N` along the hand
        frame's y (into the face), compliant in the face's plane and about every axis of the hand."""
        from kpid.wire import AxisDirection, PlaneTangentDirection

        return self._specs(hand, [(f"push_{hand}", AxisDirection(axis=(0.0, 1.0, 0.0), frame=f"{hand}_palm"), "constrained",
                                   PUSH_FORCE_RANGE_N),
                                  (f"slide_{hand}", PlaneTangentDirection(normal=(0.0, 1.0, 0.0), frame=f"{hand}_palm"),
                                   "compliant")],
                           [(f"wrist_x_{hand}", (1.0, 0.0, 0.0), "compliant"), (f"wrist_y_{hand}", (0.0, 1.0, 0.0), "compliant"),
                            (f"wrist_z_{hand}", (0.0, 0.0, 1.0), "compliant")])

    def hold_plan(self, p_pd: np.ndarray, R_pd: np.ndarray) -> list[dict]:
        """The hold stage from the pelvis at ``p_pd`` (door frame, rotation ``R_pd``): at each waypoint
        {"t", "theta" (the door), "shift" (the pelvis, door x, y), "right": (s, z), "left": (s, z, off)}
        (a hand's point ``s`` from the estimated hinge along the far face, at height z, its pushing
        side ``off`` off it). The right palm stays 3 cm in from the estimated free edge and opens the
        door from the swing's angle to :data:`HOLD_RAD`, its reference (pressed :data:`PUSH_DEPTH_M`
        into the face) going from the swing's last one to :data:`HOLD_RIGHT_PELVIS` from the pelvis:
        the body path is what keeps it there (the body steps left, behind the leaf's free edge). The
        left hand comes to the face 3 cm nearer the hinge and below the right palm
        (:data:`HOLD_LEFT_PELVIS_XZ`): 4 cm off it at :data:`HOLD_LEFT_AT` of the stage, pressed
        :data:`PUSH_DEPTH_M` into it at the end."""
        s_r = self.est.width_m - PUSH_IN_FROM_EDGE_M
        z0 = float(p_pd[2])
        o0 = self._face_point(PUSH_HAND, SWING_RAD, -PUSH_DEPTH_M, s_r, z0 + PUSH_HEIGHT_ABOVE_PELVIS_M) - p_pd
        o1 = R_pd @ np.asarray(HOLD_RIGHT_PELVIS)
        s_l = s_r - (HOLD_LEFT_PELVIS_XZ[0] - HOLD_RIGHT_PELVIS[0])
        out = []
        for k in range(1, N_PATH + 1):
            u = k / N_PATH
            th = SWING_RAD + (HOLD_RAD - SWING_RAD) * _smooth(u)
            o = o0 + _smooth(u) * (o1 - o0)
            z_r = z0 + float(o[2])
            shift = (self._face_point(PUSH_HAND, th, -PUSH_DEPTH_M, s_r, z_r) - o - p_pd)[:2]
            left = None
            if u >= HOLD_LEFT_AT - 1e-9:
                off = 0.04 + (-PUSH_DEPTH_M - 0.04) * _smooth((u - HOLD_LEFT_AT) / (1.0 - HOLD_LEFT_AT))
                left = (s_l, z0 + HOLD_LEFT_PELVIS_XZ[1], off)
            out.append({"t": HOLD_S * u, "theta": th, "shift": shift, "right": (s_r, z_r), "left": left})
        return out

    def hold(self, backend):
        """Stage 6, the first of the walk through: open the door further with the right palm and put
        the back of the left hand on its far face too (:meth:`hold_plan`); both hands push. Returns
        (contract, base plan)."""
        fr = self._frame(backend)
        R_pd, p_pd = fr
        pts_r, pts_l, plan = [], [], []
        for w in self.hold_plan(p_pd, R_pd):
            th, sh = w["theta"], w["shift"]
            s_r, z_r = w["right"]
            pts_r.append((self._pel(fr, self._face_point(PUSH_HAND, th, -PUSH_DEPTH_M, s_r, z_r), sh), self._rot(fr, push_rot(th)), w["t"]))
            if w["left"] is not None:
                s_l, z_l, off = w["left"]
                pts_l.append((self._pel(fr, self._face_point(HAND, th, off, s_l, z_l), sh), self._rot(fr, push_rot(th)), w["t"]))
            plan.append((w["t"], sh))
        c = self._contract("hold", {PUSH_HAND: self._waypoints(pts_r), HAND: self._waypoints(pts_l)},
                           self._push_specs(PUSH_HAND) + self._push_specs(HAND), HOLD_STAGE_S,
                           f"Push the door open further with the right palm, to about {math.degrees(HOLD_RAD):.0f} degrees, "
                           f"stepping left behind its edge, and put the back of the left hand on the far side of the door too; "
                           f"both hands push it ({PUSH_FORCE_RANGE_N[0]:g}-{PUSH_FORCE_RANGE_N[1]:g} N each).")
        return c, plan

    def walk_in_plan(self, p_pd: np.ndarray, R_pd: np.ndarray) -> list[dict]:
        """The walk-in from the pelvis at ``p_pd`` (as :meth:`hold_plan`; "left": (s, z, off)): the
        back of the left hand, pressed into the far face, holds the door and opens it to
        :data:`WALK_IN_RAD`. First (:data:`WALK_IN_SIDESTEP_S`) the body steps right, away from the
        leaf, the hand staying where it is on the face (its reference's offset from the pelvis going
        to :data:`WALK_IN_LEFT_PELVIS`'s y) and the pelvis going down by ``"lower"``
        (:data:`WALK_IN_LOWER_M`); then (at :data:`WALK_IN_SPEED_M_S` cruise, :func:`_ramp`) the body
        walks forward into the doorway beside the leaf while the hand slides along the face toward
        the hinge to :data:`HOLD_LET_GO_M` from it (its offset going to :data:`WALK_IN_LEFT_PELVIS`'s
        x). The body path is what keeps the hand there."""
        z_l = float(p_pd[2]) + HOLD_LEFT_PELVIS_XZ[1]
        s0 = self.est.width_m - PUSH_IN_FROM_EDGE_M - (HOLD_LEFT_PELVIS_XZ[0] - HOLD_RIGHT_PELVIS[0])
        o0 = self._face_point(HAND, HOLD_RAD, -PUSH_DEPTH_M, s0, z_l) - p_pd
        o1 = R_pd @ np.array([WALK_IN_LEFT_PELVIS[0], WALK_IN_LEFT_PELVIS[1], HOLD_LEFT_PELVIS_XZ[1]])
        # the forward part's length: the hand's slide along the face less its change of offset
        dx = abs(float(self._face_point(HAND, WALK_IN_RAD, -PUSH_DEPTH_M, HOLD_LET_GO_M, z_l)[0] - o1[0])
                 - float(self._face_point(HAND, HOLD_RAD, -PUSH_DEPTH_M, s0, z_l)[0] - o0[0]))
        T_f = max(WALK_IN_FORWARD_MIN_S, dx / (WALK_IN_SPEED_M_S * (1.0 - RAMP)))
        T = WALK_IN_SIDESTEP_S + T_f
        n1, n2 = 4, N_PATH + 3
        out = []
        for k in range(1, n1 + n2 + 1):
            a = _smooth(min(1.0, k / n1))  # the sideways part
            b = _ramp(max(0.0, (k - n1) / n2), RAMP)  # the forward part
            t = WALK_IN_SIDESTEP_S * min(1.0, k / n1) + T_f * max(0.0, (k - n1) / n2)
            th = HOLD_RAD + (WALK_IN_RAD - HOLD_RAD) * _smooth(t / T)
            o = o0 + np.array([b * (o1[0] - o0[0]), a * (o1[1] - o0[1]), 0.0])
            s = s0 + (HOLD_LET_GO_M - s0) * b
            shift = (self._face_point(HAND, th, -PUSH_DEPTH_M, s, z_l) - o - p_pd)[:2]
            out.append({"t": t, "theta": th, "shift": shift, "lower": WALK_IN_LOWER_M * a, "right": None,
                        "left": (s, z_l, -PUSH_DEPTH_M)})
        return out

    def _let_go(self, backend, fr, hand: str):
        """A hand backs off the door's face (against its push, moving with the body), then tucks in
        front of the hip: a waypoints motion."""
        palm, R_palm = self.inst.palm_door(backend, hand)  # where the hand is on the door (proprioception)
        off = palm - LET_GO_OFF_M * R_palm[:, 1]
        return self._waypoints([(self._pel(fr, off), self._rot(fr, R_palm), LET_GO_S),
                                (TUCK[hand], self._tuck_quat(hand), LET_GO_S + TUCK_S)])

    def walk_in(self, backend):
        """Stage 7: the right palm lets go (backs off the face, tucks in); the back of the left hand
        holds the door open and slides along its far face while the body steps right and then forward
        into the doorway beside the leaf (:meth:`walk_in_plan`). Returns (contract, base plan)."""
        fr = self._frame(backend)
        R_pd, p_pd = fr
        pts, plan = [], []
        for w in self.walk_in_plan(p_pd, R_pd):
            s_l, z_l, off = w["left"]
            pts.append((self._pel(fr, self._face_point(HAND, w["theta"], off, s_l, z_l), w["shift"]),
                        self._rot(fr, push_rot(w["theta"])), w["t"]))
            plan.append((w["t"], np.array([w["shift"][0], w["shift"][1], -w["lower"]])))
        c = self._contract("walk_in", {HAND: self._waypoints(pts), PUSH_HAND: self._let_go(backend, fr, PUSH_HAND)},
                           self._push_specs(HAND), plan[-1][0] + WALK_IN_END_S,
                           f"Take the right hand off the door and tuck it in; hold the door open with the back of the left hand "
                           f"({PUSH_FORCE_RANGE_N[0]:g}-{PUSH_FORCE_RANGE_N[1]:g} N) while stepping right and then forward into "
                           f"the doorway, the hand sliding along the door toward its hinge.")
        return c, plan

    def walk_plan(self, p_pd: np.ndarray) -> list[tuple[float, np.ndarray]]:
        """The walk's base plan from the pelvis at ``p_pd`` (door frame): [(t [s], pelvis shift)]: a
        straight line at :data:`WALK_SPEED_M_S` to the goal :data:`WALK_PAST_M` past the wall's far
        face, 5 cm right of the estimated doorway's centre line (away from the leaf)."""
        hx, hy = self.est.hinge_xy
        goal = np.array([hx + WALL_THICKNESS_M + WALK_PAST_M, hy - 0.5 * self.est.width_m - WALK_RIGHT_M]) - p_pd[:2]
        T = float(np.linalg.norm(goal)) / (WALK_SPEED_M_S * (1.0 - RAMP))
        return [(WALK_START_S, np.zeros(2))] + [(WALK_START_S + T * k / (2 * N_PATH), _ramp(k / (2 * N_PATH), RAMP) * goal)
                                                for k in range(1, 2 * N_PATH + 1)]

    def walk(self, backend):
        """Stage 8: the left hand lets go of the door (backs off its face, tucks in) and the body walks
        through the doorway (:meth:`walk_plan`). Returns (contract, base plan)."""
        from kpid.wire import HoldMotion

        fr = self._frame(backend)
        plan = self.walk_plan(fr[1])
        c = self._contract("walk", {HAND: self._let_go(backend, fr, HAND), PUSH_HAND: HoldMotion(frame="pelvis")}, [],
                           plan[-1][0] + 1.0, "Let go of the door: take the left hand off it and tuck it in; walk through the "
                           "doorway, keeping right, away from the door.")
        return c, plan


@lru_cache(maxsize=1)
def _robot_model():
    from kpid.robot_model import RobotModel

    return RobotModel.load()


class DoorTask:
    """The door task family: ``instance(seed, overrides)`` draws one trial."""

    name = "door"

    def params(self) -> ParamTable:
        """The trial parameters (:data:`PARAMS`)."""
        return PARAMS

    def instance(self, seed: int, overrides: Mapping | None = None) -> DoorInstance:
        return DoorInstance(DoorParams.draw(trial_seed(seed), overrides))
