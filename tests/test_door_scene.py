"""The door scene, its randomisation and its success test, checked without any controller.

Committed before any of kpid's controllers ran on the scene. The door rests shut and latched;
the latch releases only past its threshold (the lever driven directly); the closer pulls an
opened door back with its closed-form torque and in its drawn closing time, and it latches
again; the hand closes only within its capture envelope and the grasp breaks above its
thresholds (forces applied to the hand); the draws stay in their ranges and an override keeps
the other draws; every stage's contract validates, its targets are within the arms' reach
(ArmIK) and its body path clear of the leaf for seeds 0-9; the stand-in tracker steps back,
round the door's swing and through the doorway without touching the frame (arms PD-held, the
door moved along the plan by setting its angle); the task is physically completable (a joint-PD
arm along the true lever and door arcs unlatches the door and pulls it open with the grasp held;
this check found the scene's angles read as degrees before any controller ran); the success test
passes a robot standing past the doorway and fails one that is not. Arms move only by joint PD
(with the simulated arm's own gravity as feed-forward) on IK postures through LowCmd; objects and
the robot's base are placed by setting their poses."""

from __future__ import annotations

import itertools
import math

import mujoco
import numpy as np
import pytest

from kpid.backend.lowlevel import LowCmd
from kpid.backend.mujoco_backend import MujocoBackend
from kpid.config import load_config
from kpid.sim.reach import GripReach
from kpid.sim.tasks import available_tasks, get_task
from kpid.sim.tasks import door as D
from kpid.sim.tasks.box import _stance

CFG = load_config()
NS = 1_000_000_000


def _backend(inst):
    be = MujocoBackend(CFG.model_path(), CFG.sim, scene=inst.scene_path, palms=dict(CFG.model.palms))
    be.reset(q_motor_init=inst.initial_q_motor())
    inst.setup(be)
    return be


def _run(be, inst, seconds: float, q_arm=None, kp: float = 40.0, kd: float = 2.0, each=None, t0: int | None = None) -> int:
    """Step ``seconds`` with the arms PD-held at ``q_arm`` (default: where they are), with the
    simulated arm's own gravity and bias torques as feed-forward (so a held posture does not sag)."""
    cmd = LowCmd()
    t = be.t_ns if t0 is None else t0
    end = t + round(seconds * NS)
    q_hold = None
    while t < end:
        t += 2_000_000
        if each is not None:
            each(t)
        be.advance(t)
        s = be.read_state()
        if s is None:
            continue
        if q_hold is None:
            q_hold = s.q.copy() if q_arm is None else np.asarray(q_arm, dtype=float)
        cmd.mode[15:29] = 1
        cmd.q[15:29] = q_hold[15:29]
        cmd.kp[15:29] = kp
        cmd.kd[15:29] = kd
        cmd.tau[15:29] = be.mj_data.qfrc_bias[be.dof_adr[15:29]]
        be.write_command(cmd, t)
        inst.update(be, t * 1e-9)
    return t


_REACH: dict = {}


def _ik(rm, hand, pos, rot, q0=None):
    """ArmIK (pelvis frame, stance legs) from the default posture and, if given, from ``q0``: the better."""
    if hand not in _REACH:
        _REACH[hand] = GripReach(rm, hand, _stance(), posture=(0.0, 0.1 if hand == "left" else -0.1, 0.0, 0.0, 0.0, 0.0, 0.0))
    g = _REACH[hand]
    a = g._solve(g.posture, np.asarray(pos, dtype=float), rot, 80, np.array([0.0, 1.0, 0.0]), 0.0)
    if q0 is None:
        return a
    b = g._solve(np.asarray(q0, dtype=float), np.asarray(pos, dtype=float), rot, 80, np.array([0.0, 1.0, 0.0]), 0.0)
    return b if (b.pos_error_m, -b.limit_margin_rad) < (a.pos_error_m, -a.limit_margin_rad) else a


def _palm_on_lever(inst, theta: float, alpha: float):
    """(position, rotation) of the left palm on the true lever turned by ``alpha``, the door open ``theta`` (door frame)."""
    t, p = inst.truth, inst.p
    o = np.array([-D.PALM_BEHIND_M, p.grip_along_m, D.PALM_ABOVE_M])
    pos = t.about_hinge(t.spindle + D.lever_rot(alpha) @ o, theta)
    return pos, D.door_rot(theta) @ D.lever_rot(alpha) @ D.PALM_ON_LEVER


def _place(be, inst, rm, shift, theta, alpha, arms: dict) -> None:
    """Put the pelvis ``shift`` (door x, y) from its start, the door and lever at their angles, and
    the arms at ``arms`` (hand: (7,) joints); kinematics only."""
    m, d = be.mj_model, be.mj_data
    ids = inst._need()
    rq = be._rq
    d.qpos[rq:rq + 3] = inst.from_door(inst.base0 + np.array([shift[0], shift[1], 0.0]))
    d.qpos[ids.hinge_q], d.qpos[ids.lever_q] = theta, alpha
    for h, q in arms.items():
        d.qpos[be.qpos_adr[rm.arm_motor_idx[h]]] = q
    mujoco.mj_forward(m, d)


def _base_end(be, inst) -> np.ndarray:
    """The commanded base path's final pelvis position, as a shift (door x, y) from the start."""
    pos = np.asarray(be.tracker.path.pose(1e6)[0])
    return inst.to_door(pos)[:2] - inst.base0[:2]


def _stages(seed: int, overrides=None, reach: bool = True):
    """The commander's eight contracts with the world placed as each previous stage planned it
    (the door and lever at their planned angles on the true hinge, the pelvis where the base plan
    ends, the arms by IK on the true lever / at the last waypoint). Returns (inst, backend,
    contracts, [(label, hand, waypoint time, IK solution)], the base keyframes each stage set,
    the planned pelvis shifts after the pull, the swing, the hold and the walk-in). ``reach=False``
    skips the ArmIK check of every waypoint (the arms are still placed by IK)."""
    rm = D._robot_model()
    inst = get_task("door").instance(seed, overrides)
    be = _backend(inst)
    keys: list = []
    set_base = be.set_base_path

    def record(kf):
        keys.append([(float(t), tuple(float(v) for v in p), float(y)) for t, p, y in kf])
        set_base(kf)

    be.set_base_path = record
    H, pel = D.HAND, inst.base0
    sols: list = []

    def check(c, hand, label):
        if not reach:
            return
        q = None
        for w in getattr(c.motions, hand).waypoints:
            if w.quat_wxyz is None:
                continue
            from kpid.kernel.so3 import quat_wxyz_to_matrix

            s = _ik(rm, hand, w.pos_m, quat_wxyz_to_matrix(np.array(w.quat_wxyz)), q)
            q = s.q_arm
            sols.append((label, hand, w.time_s, s))

    cs = [inst.contract(be)]
    check(cs[-1], H, "grasp")
    x, R = _palm_on_lever(inst, 0.0, 0.0)
    _place(be, inst, rm, (0.0, 0.0), 0.0, 0.0, {H: _ik(rm, H, x - pel, R).q_arm})
    cs.append(inst.revise(be, 4.0))
    check(cs[-1], H, "unlatch")
    x, R = _palm_on_lever(inst, D.AJAR_RAD, D.LEVER_TRAVEL_RAD)
    _place(be, inst, rm, (0.0, 0.0), D.AJAR_RAD, D.LEVER_TRAVEL_RAD, {H: _ik(rm, H, x - pel, R).q_arm})
    inst.unlatched = True  # as the physics would have it with the lever past its threshold and the door ajar
    cs.append(inst.revise(be, 7.5))
    check(cs[-1], H, "pull")
    sh3 = _base_end(be, inst)
    x, R = _palm_on_lever(inst, D.PULL_RAD, 0.0)
    qa = _ik(rm, H, x - pel - np.array([sh3[0], sh3[1], 0.0]), R).q_arm
    _place(be, inst, rm, sh3, D.PULL_RAD, 0.0, {H: qa})
    cs.append(inst.revise(be, 13.0))
    check(cs[-1], D.PUSH_HAND, "reach")
    from kpid.kernel.so3 import quat_wxyz_to_matrix

    w = cs[-1].motions.right.waypoints[-1]
    qr = _ik(rm, D.PUSH_HAND, w.pos_m, quat_wxyz_to_matrix(np.array(w.quat_wxyz))).q_arm
    _place(be, inst, rm, sh3, D.PULL_RAD, 0.0, {H: qa, D.PUSH_HAND: qr})
    cs.append(inst.revise(be, 16.5))
    check(cs[-1], D.PUSH_HAND, "swing")
    check(cs[-1], H, "swing")
    sh5 = _base_end(be, inst)

    def last(c, hand):
        w = getattr(c.motions, hand).waypoints[-1]
        return _ik(rm, hand, w.pos_m, quat_wxyz_to_matrix(np.array(w.quat_wxyz))).q_arm

    qr, ql = last(cs[-1], D.PUSH_HAND), _ik(rm, H, D.TUCK[H], np.eye(3)).q_arm
    _place(be, inst, rm, sh5, D.SWING_RAD, 0.0, {H: ql, D.PUSH_HAND: qr})
    cs.append(inst.revise(be, 22.0))
    check(cs[-1], D.PUSH_HAND, "hold")
    check(cs[-1], H, "hold")
    sh6 = _base_end(be, inst)
    _place(be, inst, rm, sh6, D.HOLD_RAD, 0.0, {H: last(cs[-1], H), D.PUSH_HAND: last(cs[-1], D.PUSH_HAND)})
    cs.append(inst.revise(be, 26.5))
    check(cs[-1], D.PUSH_HAND, "walk_in")
    check(cs[-1], H, "walk_in")
    sh7 = _base_end(be, inst)
    _place(be, inst, rm, sh7, D.WALK_IN_RAD, 0.0, {H: last(cs[-1], H), D.PUSH_HAND: last(cs[-1], D.PUSH_HAND)})
    cs.append(inst.revise(be, 45.0))
    check(cs[-1], H, "walk")
    be.set_base_path = set_base
    return inst, be, cs, sols, keys, (sh3, sh5, sh6, sh7)


# -- the door at rest, the latch ----------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 3, 7])
def test_the_door_rests_shut_and_latched_with_the_lever_under_the_grasp_point(seed):
    inst = get_task("door").instance(seed)
    be = _backend(inst)
    p = inst.p
    ids = inst._need()
    m, d = be.mj_model, be.mj_data
    R, pel = inst.pelvis_frame(be)
    grip = d.xpos[ids.lever_body] + d.xmat[ids.lever_body].reshape(3, 3) @ (inst.truth.grasp - inst.truth.spindle)
    np.testing.assert_allclose(R.T @ (grip - pel), [p.grasp_x_m, p.grasp_y_m, p.handle_height_m + D.PALM_ABOVE_M - pel[2]],
                               atol=1e-9)
    assert m.body_mass[ids.leaf_body] == pytest.approx(p.door_mass_kg)
    _run(be, inst, 0.5)
    assert 0.0 - 1e-4 <= inst.door_angle(be) <= inst.play_rad + 1e-4 and inst.latched and not inst.unlatched
    assert abs(inst.lever_angle(be)) < math.radians(1.0)  # at its upper stop (soft limit, under the preload)
    st = inst.status(be, 0.5)
    assert st.progress == 0.0 and not st.done and st.metrics["latched"] and not inst.frame_contact


def test_the_latch_releases_only_past_its_threshold_catches_a_half_open_door_and_relatches_when_shut():
    """The lever is driven by setting its angle, the door pushed open by a 15 N·m torque on its
    hinge (more than its closer and friction): 3° below the threshold the door stays within the
    bolt's play; 3° above it opens past the strike (unlatched); released there, the lever's bolt
    no longer holds it. A bolt let go while the edge is still within the strike (half the clear
    angle) catches its lip. A door let shut latches again."""
    inst = get_task("door").instance(2)
    be = _backend(inst)
    ids = inst._need()
    d = be.mj_data
    thr = inst.p.latch_release_rad
    state = {"alpha": 0.0, "push": 0.0}

    def drive(t):
        d.qpos[ids.lever_q], d.qvel[ids.lever_v] = state["alpha"], 0.0
        d.qfrc_applied[ids.hinge_v] = state["push"]

    state.update(alpha=thr - math.radians(3.0), push=15.0)
    _run(be, inst, 0.6, each=drive)
    assert inst.door_angle(be) <= inst.play_rad + 1e-4 and inst.latched and not inst.unlatched
    state["alpha"] = thr + math.radians(3.0)
    _run(be, inst, 0.6, each=drive)
    assert inst.door_angle(be) > math.radians(5.0) and inst.unlatched and not inst.latched
    state["alpha"] = 0.0
    _run(be, inst, 0.3, each=drive)
    assert not inst.latched and inst.door_angle(be) > math.radians(5.0)
    # let it shut (from wherever the push took it): the closer brings it back and the bolt rides
    # over its bevel into the strike
    state["push"] = 0.0
    for _ in range(100):
        _run(be, inst, 0.1, each=drive)
        if inst.latched:
            break
    assert inst.latched and inst.door_angle(be) <= inst.play_rad + 1e-4
    # caught on the lip: the bolt springs out with the edge 7 mm off the strike
    inst2 = get_task("door").instance(2)
    be2 = _backend(inst2)
    ids2 = inst2._need()
    d2 = be2.mj_data
    state2 = {"alpha": thr + math.radians(3.0)}
    half = 0.5 * inst2.clear_rad

    def hold_half(t):
        d2.qpos[ids2.lever_q], d2.qvel[ids2.lever_v] = state2["alpha"], 0.0
        if state2["alpha"] > thr:  # hold the door half way while the bolt is withdrawn
            d2.qpos[ids2.hinge_q], d2.qvel[ids2.hinge_v] = half, 0.0
        d2.qfrc_applied[ids2.hinge_v] = 15.0

    _run(be2, inst2, 0.2, each=hold_half)
    state2["alpha"] = 0.0
    _run(be2, inst2, 0.6, each=hold_half)
    assert inst2.latched and inst2.door_angle(be2) <= half + 1e-3 and not inst2.unlatched


def _stand_clear(be, inst) -> None:
    """Stand the robot 1.5 m to the right of the doorway, out of the leaf's swing (it starts in it)."""
    w = inst.from_door(np.array([-0.5, -inst.p.door_width_m - 1.5, 0.0]))
    yaw = math.atan2(inst.R_D[1, 0], inst.R_D[0, 0])
    q = inst.initial_q_motor()
    be.reset(q_motor_init=q, base_pose=be.standing_base_pose(q, w[0], w[1], yaw))


def test_the_closer_pulls_an_opened_door_back_in_its_closing_time_with_its_closed_form_torque():
    """The spring's torque is -(tau0 + k theta) (MuJoCo's joint spring with the preload as its
    reference); released at 90° the door reaches 12° within 10 % (+25 % for the door's inertia,
    which the quasi-static formula leaves out) of the drawn closing time, faster when it is
    overridden shorter, then latches."""
    times = {}
    for T in (5.0, 7.5):
        inst = get_task("door").instance(5, {"closer_time_s": T})
        be = _backend(inst)
        _stand_clear(be, inst)
        ids = inst._need()
        d = be.mj_data
        p = inst.p
        d.qpos[ids.hinge_q] = math.radians(90.0)
        inst.latch_limit = None
        be.mj_model.jnt_range[ids.hinge, 1] = D.DOOR_OPEN_MAX_RAD
        mujoco.mj_forward(be.mj_model, d)
        assert d.qfrc_spring[ids.hinge_v] == pytest.approx(-(p.closer_torque_nm + p.closer_rate_nm_rad * math.pi / 2), rel=1e-9)
        seen = {}

        def watch(t, inst=inst, be=be, seen=seen):
            if "t12" not in seen and inst.door_angle(be) <= math.radians(12.0):
                seen["t12"] = t * 1e-9

        _run(be, inst, T * 1.5, each=watch)
        assert "t12" in seen
        times[T] = seen["t12"]
        assert 0.9 * T <= seen["t12"] <= 1.25 * T, (T, seen)
        assert inst.latched and inst.door_angle(be) <= inst.play_rad + 1e-4
    assert times[5.0] < times[7.5]


# -- the grasp ---------------------------------------------------------------------------------------


def _grasp_posture(inst, be, offset=(0.0, 0.0, 0.0)) -> np.ndarray:
    rm = D._robot_model()
    x, R = _palm_on_lever(inst, 0.0, 0.0)
    q = _stance().copy()
    q[np.asarray(rm.arm_motor_idx[D.HAND])] = _ik(rm, D.HAND, x - inst.base0 + np.asarray(offset), R).q_arm
    return q


def test_the_hand_closes_only_within_its_capture_envelope():
    for off, ok in (((0.0, 0.0, 0.0), True), ((0.0, 0.0, 0.04), False)):
        inst = get_task("door").instance(1)
        be = _backend(inst)
        _run(be, inst, 1.0, q_arm=_grasp_posture(inst, be, off), kp=60.0)
        dist, _ang = inst.grasp_error(be)
        assert inst.close_hand(be, 1.0) is ok
        if ok:
            assert dist < D.GRASP_CAPTURE_M and inst.attached and be.mj_data.eq_active[inst._need().grasp] == 1
            _run(be, inst, 0.3)
            assert inst.attached and not inst.lost
        else:
            assert dist > D.GRASP_CAPTURE_M and "grasp missed" in inst.missed
            st = inst.status(be, 1.0)
            assert st.failed and "grasp missed" in st.reason and st.metrics["stages_completed"] == 0


@pytest.mark.parametrize("load,broken,what", [((0.0, 25.0, 0.0, 0.0, 0.0, 0.0), False, ""),
                                              ((0.0, 60.0, 0.0, 0.0, 0.0, 0.0), True, "along the lever"),
                                              ((0.0, 0.0, 0.0, 0.0, 0.0, 10.0), True, "torque")])
def test_the_grasp_breaks_above_its_thresholds(load, broken, what):
    """A wrench applied to the grasping hand (xfrc on its wrist link) for 0.3 s while the hand holds
    the latched door's lever: 25 N along the bar holds; 60 N along it, or 10 N·m about the vertical
    (the arm's joint PD takes about 2.5 N·m of it, the weld the rest), breaks the grasp (a failure
    naming the load), and the weld is released."""
    inst = get_task("door").instance(1)
    be = _backend(inst)
    _run(be, inst, 1.0, q_arm=_grasp_posture(inst, be), kp=60.0)
    assert inst.close_hand(be, 1.0)
    ids = inst._need()
    hand_body = int(be.mj_model.site_bodyid[ids.palm[D.HAND]])
    w = np.asarray(load, dtype=float)
    w[:3] = inst.R_D @ w[:3]
    w[3:] = inst.R_D @ w[3:]

    def push(t):
        be.mj_data.xfrc_applied[hand_body] = w

    _run(be, inst, 0.3, each=push)
    st = inst.status(be, 1.3)
    if broken:
        assert st.failed and "grasp lost" in st.reason and what in st.reason and st.metrics["grasp_lost"] == 1
        assert be.mj_data.eq_active[ids.grasp] == 0 and not st.metrics["grasp_attached"]
    else:
        assert not st.failed and inst.attached and st.metrics["grasp_lost"] == 0
        assert 15.0 < st.metrics["peak_handle_force_n"] < D.GRASP_BREAK_ALONG_N


# -- parameters ---------------------------------------------------------------------------------------


def test_the_draws_stay_in_their_ranges_and_an_override_keeps_the_other_draws():
    assert "door" in available_tasks() and get_task("door").params() is D.PARAMS
    assert D.PARAMS.names == tuple(f for f in D.DoorParams.__dataclass_fields__ if f != "seed")
    ranges = {"door_width_m": D.DOOR_WIDTH_RANGE_M, "door_mass_kg": D.DOOR_MASS_RANGE_KG,
              "handle_height_m": D.HANDLE_HEIGHT_RANGE_M, "lever_length_m": D.LEVER_LENGTH_RANGE_M,
              "grasp_x_m": D.GRASP_X_RANGE_M, "grasp_y_m": D.GRASP_Y_RANGE_M,
              "lever_torque_rest_nm": D.LEVER_TORQUE_REST_RANGE_NM, "lever_torque_stop_nm": D.LEVER_TORQUE_STOP_RANGE_NM,
              "latch_release_rad": D.LATCH_RELEASE_RANGE_RAD, "closer_torque_nm": D.CLOSER_TORQUE_RANGE_NM,
              "closer_rate_nm_rad": D.CLOSER_RATE_RANGE_NM_RAD, "closer_time_s": D.CLOSER_TIME_RANGE_S,
              "hinge_friction_nm": D.HINGE_FRICTION_RANGE_NM, "hinge_error_m": D.HINGE_ERROR_RANGE_M}
    signs = set()
    for seed in range(200):
        p = D.DoorParams.draw(seed)
        for name, (lo, hi) in ranges.items():
            assert lo <= getattr(p, name) <= hi, (seed, name)
        assert D.HANDLE_ERROR_RANGE_M[0] - 1e-12 <= np.linalg.norm(p.handle_error()) <= D.HANDLE_ERROR_RANGE_M[1] + 1e-12
        assert np.linalg.norm(p.hinge_error()) == pytest.approx(p.hinge_error_m)
        assert D.WIDTH_ERROR_RANGE_M[0] <= abs(p.width_error_m) <= D.WIDTH_ERROR_RANGE_M[1]
        signs.add(p.width_error_m > 0)
        assert 5.0 < p.closer_damping_nms_rad < 60.0 and p.lever_stiffness_nm_rad > 0.0
        est = D.DoorGeometry.estimated(p)
        assert np.linalg.norm(est.hinge_xy) == pytest.approx(p.hinge_error_m)
        assert est.width_m - p.door_width_m == pytest.approx(p.width_error_m)
    assert signs == {True, False}
    a = D.DoorParams.draw(11)
    b = D.DoorParams.draw(11, {"door_width_m": 0.95, "closer_torque_nm": "8:9"})
    assert b.door_width_m == 0.95 and 8.0 <= b.closer_torque_nm <= 9.0
    for f in D.PARAMS.names:
        if f not in ("door_width_m", "closer_torque_nm"):
            assert getattr(a, f) == getattr(b, f), f
    assert D.PARAMS.warnings({"door_width_m": 0.95}) and not D.PARAMS.warnings({"door_width_m": 0.85})
    with pytest.raises(D.TaskError, match="door_mass_kg"):
        D.DoorParams.draw(1, {"door_mass_kg": -3.0})
    inst = get_task("door").instance(4, {"hinge_friction_nm": 0.5})
    assert inst.params["hinge_friction_nm"] == 0.5 and inst.params["seed"] == 4


# -- the stages -------------------------------------------------------------------------------------------


def test_every_stage_validates_reaches_its_targets_and_keeps_the_body_off_the_leaf():
    """Seeds 0-9: the eight contracts come in order (grasp, unlatch, pull, reach, swing, hold,
    walk_in, walk; then none); for seeds 0, 5 and 9 (ArmIK takes 5 s a seed) every waypoint with
    an orientation is reached by ArmIK within 2 mm with every joint at least 0.1 rad inside its
    limits (all of 0-9 did when the walk-through stages were written); the stage specs are the ones the docstring
    names, and the planned pelvis keeps a 17 cm disc clear of the true leaf along the pull, the
    swing, the hold and the walk-in (the door at its planned angles)."""
    worst = (0.0, math.inf)
    for seed in range(10):
        inst, be, cs, sols, keys, (sh3, sh5, _sh6, _sh7) = _stages(seed, reach=seed in (0, 5, 9))
        assert [c.id.rsplit("-", 1)[1] for c in cs] == ["grasp", "unlatch", "pull", "reach", "swing", "hold", "walk_in", "walk"]
        assert inst.revise(be, 70.0) is None and len(keys) == 5
        for label, hand, t, s in sols:
            worst = (max(worst[0], s.pos_error_m), min(worst[1], s.limit_margin_rad))
            assert s.pos_error_m < 2e-3 and s.limit_margin_rad > 0.1, (seed, label, hand, t, s.pos_error_m, s.limit_margin_rad)
        reqs = {c.id.rsplit("-", 1)[1]: {(sp.name, sp.requirement, sp.space) for sp in c.specs} for c in cs}
        assert ("lever_turn", "tracking", "rotational") in reqs["unlatch"]
        assert {("open_x", "compliant", "translational"), ("open_y", "compliant", "translational"),
                ("open_z", "compliant", "translational")} <= reqs["pull"]
        assert ("push", "constrained", "translational") in reqs["swing"] and not reqs["grasp"] and not reqs["walk"]
        assert {("push_right", "constrained", "translational"), ("push_left", "constrained", "translational")} <= reqs["hold"]
        assert ("push_left", "constrained", "translational") in reqs["walk_in"]
        assert not any(n.endswith("_right") for n, _r, _s in reqs["walk_in"])
        ranges = {sp.name: tuple(sp.force_range) for c in cs for sp in c.specs if sp.requirement == "constrained"}
        assert set(ranges.values()) == {D.PUSH_FORCE_RANGE_N}
        W = inst.p.door_width_m
        pel = inst.base0[:2]
        for k in range(11):
            u = D._smooth(k / 10)
            th = D.AJAR_RAD + (D.PULL_RAD - D.AJAR_RAD) * u
            assert D.robot_clearance(pel + u * sh3, th, W) > 0.0 or k == 0, (seed, "pull", k)
            th = D.PULL_RAD + (D.SWING_RAD - D.PULL_RAD) * u
            r0 = np.hypot(*(pel + sh3 - inst.est.hinge_xy))
            assert D.robot_clearance(pel + sh3 + u * (sh5 - sh3), th, W) > 0.0 or \
                np.hypot(*(pel + sh3 + u * (sh5 - sh3))) > r0, (seed, "swing", k)
        for c, kf, th0, th1 in (("hold", keys[2], D.SWING_RAD, D.HOLD_RAD), ("walk_in", keys[3], D.HOLD_RAD, D.WALK_IN_RAD)):
            ts = [k[0] for k in kf]
            for k in range(len(kf) - 1):
                a, b = inst.to_door(np.asarray(kf[k][1]))[:2], inst.to_door(np.asarray(kf[k + 1][1]))[:2]
                for j in range(5):
                    u = j / 4
                    th = th0 + (th1 - th0) * ((ts[k] + u * (ts[k + 1] - ts[k])) - ts[0]) / (ts[-1] - ts[0])
                    assert D.robot_clearance(a + u * (b - a), th, W) > 0.0, (seed, c, k, j)
        walk_goal = inst.to_door(np.asarray(be.tracker.path.pose(1e6)[0]))
        assert walk_goal[0] == pytest.approx(inst.est.hinge_xy[0] + D.WALL_THICKNESS_M + D.WALK_PAST_M, abs=1e-6)
    assert worst[0] < 2e-3 and worst[1] > 0.1


@pytest.mark.parametrize("width,first", [(0.90, "pull"), (0.80, "hold")])
def test_the_tracker_steps_back_round_the_swing_and_walks_through_without_touching_the_frame(width, first):
    """The base paths the pull, the swing, the hold, the walk-in and the walk command (for the 0.80 m
    door from the hold on, the robot put standing where the swing's path ends: the tests' time),
    run on the stand-in tracker with the arms PD-held beside the body and the door moved along the
    plan by setting its angle (3 to 50 degrees during the pull, 50 to 75 during the swing, 75 to 90
    during the hold, 90 to 95 during the walk-in and 95 during the walk, as the plans have it; held
    there the leaf does not close behind the robot as its closer would): the robot stays upright,
    touches neither the leaf nor the wall nor a jamb, and ends with both feet and the torso through
    the doorway (the success test passes)."""
    seed = 3
    _inst, _be, cs, _sols, keys, _shifts = _stages(seed, {"door_width_m": width}, reach=False)
    inst = get_task("door").instance(seed, {"door_width_m": width})
    be = _backend(inst)
    ids = inst._need()
    d = be.mj_data
    dur = {c.id.rsplit("-", 1)[1]: c.duration_s for c in cs}
    names = ("pull", "swing", "hold", "walk_in", "walk")
    keys = dict(zip(names, keys))
    names = names[names.index(first):]
    if first != "pull":
        x, y, _z = keys[first][0][1]
        q = inst.initial_q_motor()
        be.reset(q_motor_init=q, base_pose=be.standing_base_pose(q, x, y, keys[first][0][2]))
    starts = {first: 1.0}
    for prev, name in itertools.pairwise(names):
        starts[name] = starts[prev] + dur[prev] + 0.5
    path = []
    for name in names:
        kf = keys[name]
        t0 = kf[0][0]
        path += [(starts[name] + t - t0, p, y) for t, p, y in kf][(1 if path else 0):]
    be.set_base_path(path)
    inst.latch_limit = None
    inst._bolt_was_out = False
    # the door during each stage: (from, to, motion's start after the stage's, motion's time)
    arcs = {"pull": (D.AJAR_RAD, D.PULL_RAD, 0.0, D.PULL_S), "swing": (D.PULL_RAD, D.SWING_RAD, D.PRESS_S, D.SWING_S),
            "hold": (D.SWING_RAD, D.HOLD_RAD, 0.0, D.HOLD_S),
            "walk_in": (D.HOLD_RAD, D.WALK_IN_RAD, 0.0, dur["walk_in"] - D.WALK_IN_END_S),
            "walk": (D.WALK_IN_RAD, D.WALK_IN_RAD, 0.0, 1.0)}

    def door(t):
        s = t * 1e-9
        name = names[0]
        for n in names:
            if s >= starts[n]:
                name = n
        a, b, t_in, T = arcs[name]
        th = a + (b - a) * D._smooth((s - starts[name] - t_in) / T)
        d.qpos[ids.hinge_q], d.qvel[ids.hinge_v] = th, 0.0
        d.qpos[ids.lever_q] = D.LEVER_TRAVEL_RAD  # the bolt withdrawn: the latch leaves the door free
        if s >= starts["walk"]:
            inst.stage = 8

    t_end = path[-1][0] + 1.0
    t = _run(be, inst, t_end, each=door, kp=60.0)
    assert not inst.robot_fell(be) and not inst.frame_contact and inst.contact_max == 0.0
    assert inst.walked_through and inst.status(be, t * 1e-9).success
    if first == "pull":
        assert inst.back_max > D.STEPPED_BACK_M


def test_success_needs_both_feet_and_the_torso_past_the_doorway():
    """The robot is put standing (``MujocoBackend.reset`` with a base pose) with its pelvis 0.55 m
    past the wall's robot-side face (through), 0.12 m past it (straddling the wall) and at its
    start: only the first passes; a walk that ended 2 s ago without passing fails."""
    for x_door, through in ((D.WALL_THICKNESS_M + D.WALK_PAST_M, True), (0.12, False), (None, False)):
        inst = get_task("door").instance(6)
        be = _backend(inst)
        ids = inst._need()
        if x_door is not None:
            y = -0.5 * inst.p.door_width_m
            w = inst.from_door(np.array([x_door, y, 0.0]))
            yaw = math.atan2(inst.R_D[1, 0], inst.R_D[0, 0])
            be.reset(q_motor_init=inst.initial_q_motor(), base_pose=be.standing_base_pose(inst.initial_q_motor(), w[0], w[1], yaw))
        inst.stage = 6
        inst.t_walk_end = 0.5
        inst.latch_limit, inst._bolt_was_out = None, False

        def door_open(t, be=be, ids=ids):  # held open at 90° (set), the bolt withdrawn
            be.mj_data.qpos[ids.hinge_q], be.mj_data.qvel[ids.hinge_v] = 0.5 * math.pi, 0.0
            be.mj_data.qpos[ids.lever_q] = D.LEVER_TRAVEL_RAD

        t = _run(be, inst, 0.5, each=door_open)
        st = inst.status(be, t * 1e-9)
        assert st.success is through and inst.through(be) is through and not st.failed
        assert st.metrics["walked_through"] is through
        assert st.metrics["stages_completed"] == int(inst.unlatched) + int(through)  # the door held open, the bolt withdrawn: unlatched
        assert st.progress == pytest.approx(st.metrics["stages_completed"] / 5)
        if not through:
            t = _run(be, inst, D.WALK_GRACE_S + 0.1, each=door_open, t0=t)
            st = inst.status(be, t * 1e-9)
            assert st.failed and "not through the doorway" in st.reason


def test_a_joint_pd_hand_on_the_true_lever_unlatches_and_pulls_the_door_open():
    """The task is physically completable: the left arm, by joint PD on IK postures along the TRUE
    lever arc and door arc (from the actual pelvis at each step; no controller of kpid's), grasps
    the lever, turns it 45° (the latch releases past its threshold, not before), pulls the door
    3° ajar (unlatched) and then to 50° while the body steps back on the pull stage's base path
    (the lever let back up over the first 40 %), with the grasp held and its peak force under the
    break thresholds."""
    rm = D._robot_model()
    inst = get_task("door").instance(0)
    be = _backend(inst)
    H = D.HAND
    arm = np.asarray(rm.arm_motor_idx[H])
    ids = inst._need()

    def posture(theta, alpha, q0=None, lift=(0.0, 0.0, 0.0)):
        """The arm on the lever at (theta, alpha): the palm where the lever's grip site then is
        (where the hand closed; before that, the nominal grasp pose), from the actual pelvis."""
        if inst.attached:
            m = be.mj_model
            R_l = D.door_rot(theta) @ D.lever_rot(alpha)
            x = inst.truth.about_hinge(inst.truth.spindle, theta) + R_l @ m.site_pos[ids.grip]
            Rs = np.zeros(9)
            mujoco.mju_quat2Mat(Rs, m.site_quat[ids.grip])
            R = R_l @ Rs.reshape(3, 3)
        else:
            x, R = _palm_on_lever(inst, theta, alpha)
        Rp, pp = inst.pelvis_frame(be)
        Rpd = inst.R_D.T @ Rp
        target = Rpd.T @ (x + np.asarray(lift) - inst.to_door(pp))
        s = _ik(rm, H, target, Rpd.T @ R, q0)
        q = be.read_state().q.copy()
        q[arm] = s.q_arm
        return q

    inst.contract(be)
    t = _run(be, inst, 0.8, q_arm=posture(0.0, 0.0, lift=(-D.PREGRASP_BACK_M, 0.0, D.PREGRASP_UP_M)), kp=60.0)
    for k in range(1, 6):
        off = (1.0 - k / 5) * np.array([-D.PREGRASP_BACK_M, 0.0, D.PREGRASP_UP_M])
        t = _run(be, inst, 0.1, q_arm=posture(0.0, 0.0, lift=off), kp=60.0, t0=t)
    t = _run(be, inst, 0.4, kp=60.0, t0=t, q_arm=posture(0.0, 0.0))
    assert inst.contact_max == 0.0  # the hand came onto the lever without touching the leaf
    assert inst.revise(be, t * 1e-9).id.endswith("-unlatch") and inst.attached  # the hand closed
    thr = inst.p.latch_release_rad
    q = None
    for k in range(1, 16):
        a = D.LEVER_TRAVEL_RAD * D._smooth(k / 15)
        q = posture(0.0, a, None if q is None else q[arm])
        t = _run(be, inst, 0.1, q_arm=q, kp=60.0, t0=t)
        if inst.alpha_max < thr - math.radians(2.0):
            assert inst.latched and inst.door_angle(be) <= inst.play_rad + 1e-4
    assert inst.alpha_max > thr and not inst.unlatched and inst.door_angle(be) <= inst.play_rad + 1e-4
    for k in range(1, 11):
        q = posture(D.AJAR_RAD * k / 10, D.LEVER_TRAVEL_RAD, q[arm])
        t = _run(be, inst, 0.1, q_arm=q, kp=60.0, t0=t)
    assert inst.unlatched and not inst.latched
    c = inst.revise(be, t * 1e-9)
    assert c.id.endswith("-pull")
    n = 30
    for k in range(1, n + 1):
        u = D._smooth(k / n)
        th = D.AJAR_RAD + (D.PULL_RAD - D.AJAR_RAD) * u
        a = D.LEVER_TRAVEL_RAD * (1.0 - D._smooth(min(1.0, k / (D.LEVER_RETURN_FRACTION * n))))
        q = posture(th, a, q[arm])
        t = _run(be, inst, D.PULL_S / n, q_arm=q, kp=60.0, t0=t)
    t = _run(be, inst, 0.5, q_arm=q, kp=60.0, t0=t)
    st = inst.status(be, t * 1e-9)
    assert not st.failed and inst.attached and not inst.lost, st.reason
    assert math.degrees(inst.door_angle(be)) > 40.0 and inst.back_max > D.STEPPED_BACK_M
    assert st.metrics["peak_handle_force_n"] < D.GRASP_BREAK_ALONG_N and st.metrics["peak_handle_torque_nm"] < D.GRASP_BREAK_TORQUE_NM
    assert not inst.frame_contact and inst.contact_max == 0.0 and not inst.robot_fell(be)


def test_the_hold_and_walk_in_plans_keep_the_hands_on_the_face_within_reach_on_a_continuous_body_path():
    """Seeds 0-9, the hold and walk-in plans from the pelvis where the swing's and the hold's base
    plans end: every hand reference lies on the estimated far face (its pushing side pressed
    ``PUSH_DEPTH_M`` into it, or off it while the left hand comes in), between the hinge and the
    free edge, and within 0.55 m of its shoulder (the pelvis frame); the door angles rise from the
    swing's to the hold's to the walk-in's; the pelvis path starts where the previous stage's ends,
    with no step between waypoints faster than 0.25 m/s, and the walk-in's left hand lets go
    ``HOLD_LET_GO_M`` from the estimated hinge; the pelvis is lowered ``WALK_IN_LOWER_M`` by the
    walk-in's sidestep and stays so."""
    for seed in range(10):
        inst, _be, _cs, _sols, keys, (_sh3, sh5, sh6, sh7) = _stages(seed, reach=False)
        cmd, est = inst.cmd, inst.est
        R = np.eye(3)  # the pelvis's yaw is the door frame's throughout (the base paths keep it)
        shoulder = {"left": np.array([0.0, 0.10, 0.29]), "right": np.array([0.0, -0.10, 0.29])}

        def on_face(hand, th, p, off, est=est, seed=seed):
            side = D.PALM_SURFACE_M if hand == D.PUSH_HAND else D.HAND_BACK_M
            c = np.array([*est.hinge_xy, 0.0])
            q = D.door_rot(th).T @ (p - c)  # leaf frame: x through the leaf, -y along it
            assert q[0] == pytest.approx(D.DOOR_THICKNESS_M + side + off, abs=1e-9), (seed, hand)
            assert 0.2 < -q[1] < est.width_m, (seed, hand, -q[1])

        for name, sh_from, plan_fn, th_from in (("hold", sh5, cmd.hold_plan, D.SWING_RAD),
                                                ("walk_in", sh6, cmd.walk_in_plan, D.HOLD_RAD)):
            p0 = inst.base0 + np.array([sh_from[0], sh_from[1], 0.0])
            plan = plan_fn(p0, R)
            t_prev, sh_prev, th_prev = 0.0, np.zeros(2), th_from
            for w in plan:
                assert w["t"] > t_prev and w["theta"] >= th_prev - 1e-12, (seed, name)
                step = np.linalg.norm(np.asarray(w["shift"]) - sh_prev)
                assert step <= 0.25 * (w["t"] - t_prev) + 1e-9, (seed, name, w["t"], step)
                pel = p0 + np.array([w["shift"][0], w["shift"][1], 0.0])
                for hand in ("right", "left"):
                    if w.get(hand) is None:
                        continue
                    s, z, off = (*w[hand], -D.PUSH_DEPTH_M) if len(w[hand]) == 2 else w[hand]
                    p = cmd._face_point(hand, w["theta"], off, s, z)
                    on_face(hand, w["theta"], p, off)
                    assert np.linalg.norm(p - pel - shoulder[hand]) < 0.55, (seed, name, hand, w["t"])
                t_prev, sh_prev, th_prev = w["t"], np.asarray(w["shift"]), w["theta"]
            assert th_prev == pytest.approx(D.HOLD_RAD if name == "hold" else D.WALK_IN_RAD)
            end = sh6 if name == "hold" else sh7
            np.testing.assert_allclose(sh_from + sh_prev, end, atol=1e-9)
        assert plan[-1]["left"][0] == pytest.approx(D.HOLD_LET_GO_M)
        sidestep = [w for w in plan if w["t"] <= D.WALK_IN_SIDESTEP_S + 1e-9]
        assert sidestep[-1]["lower"] == pytest.approx(D.WALK_IN_LOWER_M) and plan[-1]["lower"] == pytest.approx(D.WALK_IN_LOWER_M)
        assert keys[3][-1][1][2] == pytest.approx(keys[3][0][1][2] - D.WALK_IN_LOWER_M)
        assert keys[4][-1][1][2] == pytest.approx(keys[3][-1][1][2])
