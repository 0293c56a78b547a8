"""The winch scene and task (kpid.sim.tasks.winch): composition, reach, drivetrain, resistance, grasp, contract, progress.

No controller: the robot's legs and waist are the backend's stand-in tracker, the arm is held by a plain
joint PD or left limp, and the crank is driven by ``qfrc_applied``.
"""

from __future__ import annotations

import json
import math

import mujoco
import numpy as np
import pytest

from kpid.backend import LowCmd
from kpid.backend.mujoco_backend import MujocoBackend
from kpid.errors import KpidError
from kpid.sim.reach import GripReach
from kpid.sim.tasks import TaskError, UnknownTaskError, available_tasks, get_task
from kpid.sim.tasks import winch as W
from kpid.wire import CircleMotion, TangentDirection, TangentNormalDirection, check_contract, decode_contract, encode

MS = 1_000_000
US500 = 500_000  # one physics step at 2 kHz [ns]


@pytest.fixture(scope="module")
def task():
    return get_task("winch")


def _trial(task, seed: int, grasp: bool = True):
    inst = task.instance(seed)
    q = inst.initial_q_motor()
    be = MujocoBackend(scene=inst.scene_path)
    be.reset(q_motor_init=q)
    inst.setup(be, grasp=grasp)
    return inst, be, q


def _hold_arms(q) -> LowCmd:
    cmd = LowCmd()
    cmd.mode[15:] = 1
    cmd.q[:] = q
    cmd.kp[15:] = 60.0
    cmd.kd[15:] = 2.0
    return cmd


def _drive_crank(inst, be, rate: float, until, cmd: LowCmd | None = None, t_max: float = 10.0, kp: float = 30.0, kd: float = 1.0):
    """Servo the crank angle to rate * (t - 0.1 s) with a PD torque in qfrc_applied at 2 kHz; the task's
    update and status at 500 Hz. Returns per-update rows (t, theta, omega, tau, status) until ``until(status)``."""
    d, ids = be.mj_data, inst._ids
    rows = []
    k = 0
    while True:
        k += 1
        t = k * US500
        ts = t * 1e-9
        be.advance(t)
        ref, wref = (rate * (ts - 0.1), rate) if ts > 0.1 else (0.0, 0.0)
        th, om = d.qpos[ids.crank_q], d.qvel[ids.crank_v]
        tau = kp * (ref - th) + kd * (wref - om)
        d.qfrc_applied[ids.crank_v] = tau
        if k % 4 == 0:
            if cmd is not None:
                be.write_command(cmd, t)
            inst.update(be, ts)
            st = inst.status(be, ts)
            rows.append((ts, float(th), float(om), float(tau), st))
            if until(st) or ts >= t_max:
                return rows


# -- registry, instances -------------------------------------------------------------------------------


def test_registry_lists_winch_and_unknown_names_raise_a_kpid_error_naming_the_choices():
    assert "winch" in available_tasks()
    assert get_task("winch").name == "winch"
    with pytest.raises(UnknownTaskError) as e:
        get_task("no-such-task")
    assert isinstance(e.value, KpidError)
    assert "winch" in str(e.value) and e.value.choices == available_tasks()


def test_instances_are_deterministic_per_seed_differ_across_seeds_and_stay_in_their_ranges(task):
    a, b, c = task.instance(7), task.instance(7), task.instance(8)
    assert a.params == b.params
    assert a.params != c.params
    for seed in range(20):
        p = task.instance(seed).p
        assert W.HANDLE_RADIUS_RANGE_M[0] <= p.handle_radius_m <= W.HANDLE_RADIUS_RANGE_M[1]
        assert W.LOAD_MASS_RANGE_KG[0] <= p.load_mass_kg <= W.LOAD_MASS_RANGE_KG[1]
        assert 0.01 <= p.centre_error_m <= 0.05 and 0.01 <= abs(p.radius_error_m) <= 0.05
        assert 0.0 <= p.high_point_angle_rad < 2 * math.pi
    assert json.loads(json.dumps(a.params)) == a.params  # JSON-able, reported with each trial
    assert np.array_equal(a.initial_q_motor(), b.initial_q_motor())
    with pytest.raises(TaskError):
        task.instance(-1)


# -- scene composition, standing, placement ---------------------------------------------------------------


def test_scene_composes_with_kpids_robot_and_the_robot_stands_holding_the_handle(task):
    inst, be, q = _trial(task, 3)
    m, d = be.mj_model, be.mj_data
    ids = inst._ids
    # the grip site sits exactly on the palm (position and orientation), the weld is active
    np.testing.assert_allclose(d.site_xpos[ids.grip], d.site_xpos[ids.palm], atol=1e-9)
    np.testing.assert_allclose(d.site_xmat[ids.grip], d.site_xmat[ids.palm], atol=1e-9)
    assert d.eq_active[ids.grasp] == 1
    centre, axis, radius = inst.true_geometry()
    np.testing.assert_allclose(centre, W.CENTRE_PELVIS_M, atol=2e-3)  # IK residual only
    np.testing.assert_allclose(axis, (0.0, 1.0, 0.0), atol=1e-9)
    z0 = float(d.xpos[be.root_body][2])
    cmd = _hold_arms(q)
    for k in range(1, 501):  # 1 s
        be.advance(k * 2 * MS)
        be.write_command(cmd, k * 2 * MS)
        inst.update(be, k * 0.002)
    st = inst.status(be, 1.0)
    assert not st.failed and not st.success, st.reason
    assert st.progress == pytest.approx(1 / 5)
    assert abs(float(d.xpos[be.root_body][2]) - z0) < 0.01
    assert abs(st.metrics["revolutions"]) < 0.01  # the friction holds the crank
    assert st.metrics["load_height_m"] == pytest.approx(0.0, abs=2e-3)  # the load rests on its support
    assert st.metrics["grasp_force_n"] < 20.0
    json.dumps(st.metrics)
    floor = m.geom("floor").id
    pairs = d.contact.geom[: d.ncon]
    names = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, int(g)) for g in pairs.ravel()}
    assert d.ncon >= 4 and (pairs == floor).any(axis=1).all(), names  # only the feet touch anything


def test_setup_refuses_a_robot_whose_palm_is_not_at_the_grasp_point(task):
    inst = task.instance(0)
    be = MujocoBackend(scene=inst.scene_path)
    be.reset()  # default arms: the palm hangs by the thigh
    with pytest.raises(TaskError, match="initial_q_motor"):
        inst.setup(be)


# -- reach --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("radius", [W.HANDLE_RADIUS_RANGE_M[1], W.HANDLE_RADIUS_RANGE_M[0]])
def test_every_point_of_the_handle_circle_is_reachable_by_armik_from_the_stance(radius):
    """36 angles, walked in the turning sense from the start: palm on the handle (< 1 mm), the palm's
    y axis along the axle (spin about it free), every joint at least 0.3 rad inside its limits."""
    rm = W._robot_model()
    reach = GripReach(rm, "right", W.stance_q_motor())
    sols = reach.circle(W.CENTRE_PELVIS_M, W.AXIS_PELVIS, radius, W.START_DIR_PELVIS, n=36)
    assert len(sols) == 36
    assert max(s.pos_error_m for s in sols) < 1e-3
    assert max(s.rot_error_rad for s in sols) < 1e-3
    assert max(s.axis_error_rad for s in sols) < 2e-3
    assert min(s.limit_margin_rad for s in sols) > 0.3
    # the walk really goes around: consecutive targets 2π/36 apart on the circle
    steps = [np.linalg.norm(sols[k + 1].target - sols[k].target) for k in range(35)]
    np.testing.assert_allclose(steps, 2 * radius * math.sin(math.pi / 36), rtol=1e-6)
    # and the grasp posture of the task is the first one (within the IK's tolerance)
    q0 = W.stance_q_motor()
    q0[rm.arm_motor_idx["right"]] = sols[0].q_arm
    k = rm.palm_kinematics(q0, np.zeros(29))["right"]
    np.testing.assert_allclose(k.pos, W.grasp_point_pelvis(radius), atol=1e-3)


# -- drivetrain and load ------------------------------------------------------------------------------------


def test_crank_torque_lifts_the_load_after_the_slack_and_needs_m_g_r_over_G_plus_friction_at_full_load(task):
    inst, be, q = _trial(task, 3, grasp=False)
    p = inst.p
    slack_angle = p.rope_slack_m / W.ROPE_PER_RAD_M
    rows = _drive_crank(inst, be, 4.0, lambda st: st.metrics["crank_angle_rad"] > slack_angle + 5.5 + 2 * math.pi + 0.3, cmd=_hold_arms(q))
    th = np.array([r[1] for r in rows])
    tau = np.array([r[3] for r in rows])
    height = np.array([r[4].metrics["load_height_m"] for r in rows])
    tension = np.array([r[4].metrics["rope_tension_n"] for r in rows])
    # slack: nothing moves the load until the rope is taken up
    before = th < slack_angle - 0.2
    assert before.sum() > 10 and np.abs(height[before]).max() < 1e-3 and tension[before].max() == 0.0
    # then it rises with the rope: 1 cm per radian once its weight hangs on the rope
    weight = p.load_mass_kg * 9.81
    full = np.flatnonzero(tension > 0.98 * weight)
    assert full.size > 0 and th[full[0]] > slack_angle
    rev = th > th[-1] - 2 * math.pi
    assert th[rev].min() > th[full[0]]  # the last revolution is at full load
    slope = np.polyfit(th[rev], height[rev], 1)[0]
    assert slope == pytest.approx(W.ROPE_PER_RAD_M, rel=0.02)
    assert inst.status(be, rows[-1][0]).metrics["load_clearance_m"] > 0.05  # off the ground
    # torque over one full-load revolution: load + friction (+ 10 % gear loss) + the high point + damping;
    # the crank's own weight averages out over the revolution
    r = inst.resistance
    load = weight * W.ROPE_PER_RAD_M
    predicted = load + (r.base_nm + r.load_loss * load) + r.high_nm * r.high_halfwidth / (2 * math.pi) + 0.02 * 4.0
    assert tau[rev].mean() == pytest.approx(predicted, rel=0.03)
    assert load / p.handle_radius_m == pytest.approx(weight * 0.01 / p.handle_radius_m)
    assert 19.0 < tau[rev].mean() / p.handle_radius_m < 40.0  # tens of newtons at the handle


# -- resistance -----------------------------------------------------------------------------------------------


def test_resistance_varies_within_a_revolution_and_peaks_at_the_drawn_high_point(task):
    for seed in range(10):
        inst = task.instance(seed)
        r, p = inst.resistance, inst.p
        th = np.linspace(0.0, 2 * math.pi, 3601)
        f = r.friction_nm(th, 0.0)
        assert f.min() > 0.0
        assert f.max() > 1.5 * f.min()
        d_peak = (th[np.argmax(f)] - p.high_point_angle_rad + math.pi) % (2 * math.pi) - math.pi
        assert abs(d_peak) < p.high_point_halfwidth_rad
        assert r.bump_nm(p.high_point_angle_rad) == pytest.approx(p.high_point_force_n * p.handle_radius_m)
        np.testing.assert_allclose([r.friction_at(float(x), 250.0) for x in th[::50]], r.friction_nm(th[::50], 250.0), rtol=1e-12)
        # the load adds (1 - efficiency) of the rope torque
        assert r.friction_nm(1.0, 300.0) - r.friction_nm(1.0, 0.0) == pytest.approx(0.1 * 300 * 0.01 * r.shape(1.0))


def test_the_torque_to_turn_the_unloaded_crank_follows_the_resistance_profile(task):
    inst, be, q = _trial(task, 5, grasp=False)
    ids, m, d = inst._ids, be.mj_model, be.mj_data
    m.tendon_range[ids.rope, 1] = 10.0  # a slack rope all revolution: friction, the crank's weight and inertia only
    rows = []
    k = 0
    rate = 1.5
    while True:
        k += 1
        t = k * US500
        ts = t * 1e-9
        be.advance(t)
        ref, wref = (rate * (ts - 0.2), rate) if ts > 0.2 else (0.0, 0.0)
        th, om = d.qpos[ids.crank_q], d.qvel[ids.crank_v]
        d.qfrc_applied[ids.crank_v] = 40.0 * (ref - th) + 1.0 * (wref - om)
        if k % 4 == 0:
            inst.update(be, ts)
            if th > 0.3:
                # what the applied torque fights: friction = applied - bias (weight) - damping - inertia
                rows.append((float(th), float(d.qfrc_applied[ids.crank_v] - d.qfrc_bias[ids.crank_v] - 0.02 * om)))
            if th > 0.3 + 2 * math.pi:
                break
    th = np.array([r[0] for r in rows])
    resist = np.array([r[1] for r in rows])
    expected = inst.resistance.friction_nm(th, 0.0)
    assert np.abs(resist - expected).max() < 0.1 * expected.max()
    p = inst.p
    d_peak = (th[np.argmax(resist)] - p.high_point_angle_rad + math.pi) % (2 * math.pi) - math.pi
    assert abs(d_peak) < p.high_point_halfwidth_rad


# -- grasp -------------------------------------------------------------------------------------------------------


def _pull(task, force, duration=0.3):
    inst, be, _q = _trial(task, 3)
    d = be.mj_data
    b = be.mj_model.body("right_wrist_yaw_link").id
    st = None
    for k in range(1, int(duration / 0.002) + 1):
        ts = k * 0.002
        d.xfrc_applied[b, :3] = np.asarray(force) * min(1.0, ts / 0.05)
        be.advance(k * 2 * MS)
        inst.update(be, ts)
        st = inst.status(be, ts)
        if st.failed:
            break
    return inst, be, st


def test_the_grasp_holds_a_pull_along_the_handle_below_the_threshold_and_breaks_above_it(task):
    F = W.GRASP_BREAK_AXIAL_N
    inst, be, st = _pull(task, (0.0, 0.5 * F, 0.0))
    assert not st.failed and st.metrics["grasp_attached"]
    assert 0.35 * F < st.metrics["grasp_axial_force_n"] < F
    inst, be, st = _pull(task, (0.0, 1.5 * F, 0.0))
    assert st.failed and not st.success
    assert "grasp lost" in st.reason and "along the handle" in st.reason
    assert be.mj_data.eq_active[inst._ids.grasp] == 0
    assert st.progress == pytest.approx(1 / 5)  # the grasp stage had been reached
    assert inst.status(be, 1.0).failed  # terminal


def test_the_grasp_breaks_when_pulled_across_the_handle_above_its_threshold(task):
    inst, be, st = _pull(task, (0.0, 0.0, -1.5 * W.GRASP_BREAK_RADIAL_N))  # at 6 o'clock: radially out
    assert st.failed and "across the handle" in st.reason
    assert inst._max_grasp_force > W.GRASP_BREAK_RADIAL_N


# -- contract -------------------------------------------------------------------------------------------------------


def test_contract_validates_and_its_circle_is_the_true_one_with_the_drawn_detector_error(task):
    for seed in (0, 1, 2):
        inst, be, _q = _trial(task, seed)
        c = inst.contract(be)
        again = decode_contract(encode(c))  # what a receiver gets
        assert again.id == c.id and again.specs == c.specs
        np.testing.assert_allclose(again.motions.right.centre_m, c.motions.right.centre_m, atol=1e-12)
        check_contract(c)
        mo = c.motions.right
        assert isinstance(mo, CircleMotion) and c.motions.left is None
        assert mo.frame == "pelvis" and mo.revolutions == 4.0 and 1.0 <= mo.rate_rad_s <= 1.5
        centre, axis, radius = inst.true_geometry()
        p = inst.p
        err = np.asarray(mo.centre_m) - centre
        assert np.linalg.norm(err) == pytest.approx(p.centre_error_m, abs=1e-9)
        assert 0.01 - 1e-5 <= np.linalg.norm(err) <= 0.05 + 1e-5
        assert abs(err @ axis) < 1e-9  # in the crank plane
        assert mo.radius_m == pytest.approx(radius + p.radius_error_m, abs=1e-12)
        tilt = math.acos(min(1.0, float(np.asarray(mo.axis) @ axis)))
        assert tilt == pytest.approx(p.axis_error_rad, abs=1e-6) and tilt < math.radians(3.01)
        tangent = [s for s in c.specs if isinstance(s.direction, TangentDirection)]
        normal = [s for s in c.specs if isinstance(s.direction, TangentNormalDirection)]
        assert len(tangent) == 1 and tangent[0].requirement == "tracking" and tangent[0].channels == ["gain", "reference"]
        assert len(normal) == 1 and normal[0].requirement == "constrained"
        cap = normal[0]
        assert cap.force_range == (None, W.FORCE_CAP_N) and cap.channels == ["gain"]
        rot = [s for s in c.specs if s.space == "rotational"]
        assert len(rot) == 3 and all(s.requirement == "compliant" and s.channels == ["gain"] for s in rot)
        assert c.timeout_s >= 2.5 * (4 * 2 * math.pi / mo.rate_rad_s)


# -- status ------------------------------------------------------------------------------------------------------


def test_progress_counts_revolutions_of_the_crank_turned_with_the_hand_attached(task):
    inst, be, _q = _trial(task, 3)  # arm limp: the crank carries the hand around
    st0 = inst.status(be, 0.0)
    assert st0.progress == pytest.approx(0.2) and not st0.failed
    rows = _drive_crank(inst, be, 3.0, lambda st: st.metrics["revolutions"] > 1.05 or st.failed, t_max=4.0)
    st = rows[-1][4]
    assert not st.failed, st.reason
    assert st.progress == pytest.approx(0.4)
    progress = [r[4].progress for r in rows]
    revs = np.array([r[4].metrics["revolutions"] for r in rows])
    assert all(b >= a for a, b in zip(progress, progress[1:]))
    first = progress.index(0.4)
    assert revs[first] >= 1.0 and revs[first - 1] < 1.0
    assert st.metrics["max_grasp_force_n"] > 0.0 and st.metrics["grasp_attached"]


def test_four_revolutions_with_the_grasp_held_is_success_and_without_a_grasp_never(task):
    inst, be, _q = _trial(task, 4)
    be.mj_data.qpos[inst._ids.crank_q] = 2 * math.pi * 4.01
    st = inst.status(be, 12.0)
    assert st.success and not st.failed and st.progress == pytest.approx(1.0)
    assert "4 revolutions" in st.reason
    inst, be, _q = _trial(task, 4, grasp=False)
    be.mj_data.qpos[inst._ids.crank_q] = 2 * math.pi * 4.01
    st = inst.status(be, 12.0)
    assert not st.success and st.progress == pytest.approx(0.8)


def test_turning_backwards_does_not_count_and_a_fallen_robot_fails(task):
    inst, be, _q = _trial(task, 6)
    d = be.mj_data
    d.qpos[inst._ids.crank_q] = -2 * math.pi * 1.5
    st = inst.status(be, 1.0)
    assert st.metrics["revolutions"] == pytest.approx(-1.5) and st.progress == pytest.approx(0.2)
    m = be.mj_model
    d.qpos[m.jnt_qposadr[m.body_jntadr[be.root_body]] + 2] = 0.3  # pelvis on the floor
    mujoco.mj_kinematics(m, d)
    st = inst.status(be, 1.0)
    assert st.failed and "fell" in st.reason


def test_revise_asks_for_the_measured_remainder_of_the_goal_at_most_max_revisions_times(task):
    """After a stage ends short (crank at 3.95 rev), the revised stage turns the measured remaining
    0.05 rev on the detector's same circle; revisions stop at MAX_REVISIONS, at the goal, and after
    a lost grasp."""
    inst, be, _q = _trial(task, 2)
    first = inst.contract(be)
    be.mj_data.qpos[inst._ids.crank_q] = 2 * math.pi * 3.95
    c = inst.revise(be, 30.0)
    assert c is not None and c.id == f"{first.id}-r1"
    mo, m0 = c.motions.right, first.motions.right
    assert mo.revolutions == pytest.approx(0.05, abs=1e-9)
    assert mo.centre_m == m0.centre_m and mo.radius_m == m0.radius_m and mo.axis == m0.axis
    assert [s.name for s in c.specs] == [s.name for s in first.specs]
    for k in range(2, W.MAX_REVISIONS + 1):
        assert inst.revise(be, 30.0 + k).id.endswith(f"-r{k}")
    assert inst.revise(be, 40.0) is None  # out of revisions
    inst2, be2, _ = _trial(task, 2)
    be2.mj_data.qpos[inst2._ids.crank_q] = 2 * math.pi * 4.0
    assert inst2.revise(be2, 30.0) is None  # the goal is met
    inst3, be3, _ = _trial(task, 2)
    be3.mj_data.eq_active[inst3._ids.grasp] = 0
    inst3.status(be3, 5.0)  # notices the released grasp
    assert inst3.revise(be3, 6.0) is None
