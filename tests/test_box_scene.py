"""The box scene, its randomisation and box_lift's success test, checked without any controller.

Committed before any of kpid's controllers ran on the scene: the carton rests on its table,
the draws stay in their documented ranges, the detector's errors are what they claim, the
commander's targets are within the arm's reach, a squeeze above the crush force crushes the
carton, and the success test passes a carton held clear for the whole hold and fails one left on
the table (the carton is moved by setting its pose, the arms by joint PD on IK postures)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from kpid.backend.lowlevel import LowCmd
from kpid.backend.mujoco_backend import MujocoBackend
from kpid.config import load_config
from kpid.sim.reach import GripReach
from kpid.sim.tasks import get_task
from kpid.sim.tasks import box as B
from kpid.sim.tasks.box_lift import HOLD_S, LIFT_M, LIFT_S

CFG = load_config()
NS = 1_000_000_000


def _backend(inst):
    be = MujocoBackend(CFG.model_path(), CFG.sim, scene=inst.scene_path, palms=dict(CFG.model.palms))
    be.reset(q_motor_init=inst.initial_q_motor())
    inst.setup(be)
    return be


def _run(be, inst, seconds: float, q_arm=None, kp: float = 40.0, kd: float = 2.0, each=None, t0: int = 0) -> int:
    """Step ``seconds`` with the arms PD-held at ``q_arm`` (default: where they start)."""
    cmd = LowCmd()
    t = t0
    q_hold = None
    while t < t0 + seconds * NS:
        t += 2_000_000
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
        be.write_command(cmd, t)
        if each is not None:
            each(t)
        inst.update(be, t * 1e-9)
    return t


@pytest.mark.parametrize("seed", [0, 3, 7])
def test_the_carton_rests_on_table_a(seed):
    inst = get_task("box_lift").instance(seed)
    be = _backend(inst)
    p0, _ = inst.carton_pose(be)
    _run(be, inst, 0.5)
    p1, _ = inst.carton_pose(be)
    assert np.linalg.norm(p1 - p0) < 1e-3
    assert inst.on == {"a": True, "b": False, "floor": False}
    assert abs(inst.clearance(be, "a")) < 1e-3 and inst.force.max() == 0.0
    assert inst.status(be, 0.5).progress == 0.0 and not inst.status(be, 0.5).done


def test_the_inertia_is_shell_plus_load_with_the_centre_of_mass_toward_the_load():
    for pos, sign in (("far", 1), ("middle", 0), ("near", -1)):
        p = B.BoxParams.draw(5, overrides={"mass": "heavy", "load_position": pos})
        M, com, I, pl = B.carton_inertia(p)
        assert M == pytest.approx(3.0) and np.sign(round(com[0], 9)) == sign and com[2] < 0.0
        assert np.allclose(I, I.T) and np.all(np.linalg.eigvalsh(I) > 0)
        assert abs(com[0]) <= 0.3 * p.box_depth_m * (3.0 - B.SHELL_MASS_KG) / 3.0 + 1e-12
    inst = get_task("box_lift").instance(5, {"mass": "medium"})
    be = _backend(inst)
    assert be.mj_model.body_mass[inst._need().carton] == pytest.approx(1.85)


def test_the_draws_stay_in_their_ranges_and_fixing_a_category_keeps_the_other_draws():
    seen = {"mass": set(), "load": set()}
    for seed in range(200):
        p = B.BoxParams.draw(seed)
        seen["mass"].add(p.mass)
        seen["load"].add(p.load_position)
        for name, rng in (("box_width_m", B.BOX_WIDTH_RANGE_M), ("box_depth_m", B.BOX_DEPTH_RANGE_M),
                          ("box_height_m", B.BOX_HEIGHT_RANGE_M), ("box_x_m", B.BOX_X_RANGE_M),
                          ("box_y_m", B.BOX_Y_RANGE_M), ("box_yaw_rad", B.BOX_YAW_RANGE_RAD),
                          ("box_z_m", B.BOX_Z_RANGE_M), ("friction", B.FRICTION_RANGE),
                          ("crush_force_n", B.CRUSH_FORCE_RANGE_N)):
            assert rng[0] <= getattr(p, name) <= rng[1], (seed, name)
        for h in ("left", "right"):
            assert B.FACE_ERROR_RANGE_M[0] - 1e-12 <= np.linalg.norm(p.face_error(h)) <= B.FACE_ERROR_RANGE_M[1] + 1e-12
            assert getattr(p, f"face_tilt_{h}_rad") <= B.FACE_TILT_MAX_RAD + 1e-12
        assert p.commander == "force_range"
    assert seen == {"mass": set(B.MASSES_KG), "load": set(B.LOAD_POSITIONS)}
    a = B.BoxParams.draw(11)
    b = B.BoxParams.draw(11, overrides={"mass": "heavy", "load_position": "near", "commander": "stiffness"})
    assert (b.mass, b.load_position, b.commander) == ("heavy", "near", "stiffness")
    assert a.box_width_m == b.box_width_m and a.face_error_right_m == b.face_error_right_m and a.friction == b.friction
    assert {B.BoxParams.draw(s, B.TRANSPORT_PARAMS).mass for s in range(30)} == {"light"}
    with pytest.raises(B.TaskError, match="mass"):
        B.BoxParams.draw(1, overrides={"mass": "huge"})


def test_the_detector_sees_each_face_with_its_error():
    inst = get_task("box_lift").instance(4)
    be = _backend(inst)
    t, d = inst.true_faces(be), inst.detected_faces(be)
    for h in ("left", "right"):
        err = np.linalg.norm(d.centre[h] - t.centre[h])
        assert B.FACE_ERROR_RANGE_M[0] - 1e-9 <= err <= B.FACE_ERROR_RANGE_M[1] + 1e-9
        tilt = math.acos(min(1.0, float(d.normal[h] @ t.normal[h])))
        assert tilt <= B.FACE_TILT_MAX_RAD + 1e-9
    assert t.normal["left"][1] < -0.99 and t.normal["right"][1] > 0.99  # inward normals
    assert np.linalg.norm(t.centre["left"] - t.centre["right"]) == pytest.approx(inst.p.box_width_m, abs=1e-6)


def test_the_commanders_contracts_validate_and_their_targets_are_within_reach(rm):
    """Seeds 0-9 at each mass, both commanders: every stage's contract passes the daemon's checks;
    the pre-grasp point, the face centre and the face centre 15 cm higher are reached by ArmIK in
    the commander's palm orientation (pelvis frame, stance legs)."""
    reach = {h: GripReach(rm, h, B._stance(), posture=(0.0, 0.1 if h == "left" else -0.1, 0.0, 0.0, 0.0, 0.0, 0.0))
             for h in ("left", "right")}
    worst = 0.0
    for seed in range(10):
        for mass in B.MASSES_KG:
            for commander in B.COMMANDERS:
                inst = get_task("box_lift").instance(seed, {"mass": mass, "commander": commander})
                be = _backend(inst)
                cs = [inst.contract(be), inst.revise(be, 1.0), inst.revise(be, 2.0)]
                assert [c.id.rsplit("-", 1)[1] for c in cs] == ["approach", "press", "lift"] and inst.revise(be, 3.0) is None
                sq = [s for s in cs[1].specs if s.name.endswith("_squeeze")]
                if commander == "force_range":
                    assert all(s.requirement == "constrained" and s.force_range == B.FORCE_RANGE_N[mass] and s.stiffness is None
                               for s in sq)
                else:
                    assert all(s.requirement == "tracking" and s.stiffness == B.ABLATION_STIFFNESS_N_M[mass] for s in sq)
                if commander != "force_range" or mass != "light":
                    continue
                f = inst.cmd.faces
                for h in ("left", "right"):
                    rot = B.BoxCommander.palm_rot(h, f.normal[h])
                    for pos in (f.centre[h] - B.PREGRASP_OUT_M * f.normal[h], f.centre[h], f.centre[h] + [0.0, 0.0, LIFT_M]):
                        sol = reach[h]._solve(reach[h].posture, pos, rot, 80, np.array([0.0, 1.0, 0.0]), 0.0)
                        worst = max(worst, sol.pos_error_m)
                        assert sol.pos_error_m < 2e-3 and sol.limit_margin_rad > 0.2, (seed, h, pos, sol.pos_error_m)
    assert worst < 2e-3


def _posture(rm, targets: dict) -> np.ndarray:
    """(29,) the stance with each hand's palm at ``targets[hand] = (pos, rot)`` (IK, pelvis frame)."""
    q = B._stance().copy()
    for h, (pos, rot) in targets.items():
        gr = GripReach(rm, h, B._stance(), posture=(0.0, 0.1 if h == "left" else -0.1, 0.0, 0.0, 0.0, 0.0, 0.0))
        sol = gr._solve(gr.posture, np.asarray(pos, dtype=float), rot, 80, np.array([0.0, 1.0, 0.0]), 0.0)
        assert sol.pos_error_m < 2e-3, (h, pos, sol.pos_error_m)
        q[np.asarray(rm.arm_motor_idx[h])] = sol.q_arm
    return q


def _squeeze(rm, inst, be, depth: float, kp: float, kd: float) -> None:
    """Joint PD through IK postures along Cartesian lines (palm frames facing the faces): hands up
    beside the body above the table's top, forward to 4 cm outside the faces, then the palm
    surfaces ``depth`` inside them (true faces), held there."""
    f = inst.true_faces(be)
    hands = ("left", "right")
    rot = {h: B.BoxCommander.palm_rot(h, f.normal[h]) for h in hands}
    out = {h: f.centre[h] - (B.PALM_SURFACE_M + 0.04) * f.normal[h] for h in hands}
    up = {h: out[h] * [0.0, 1.0, 1.0] + [0.0, 0.0, 0.05] for h in hands}
    press = {h: f.centre[h] + (depth - B.PALM_SURFACE_M) * f.normal[h] for h in hands}
    t = _run(be, inst, 0.6, q_arm=_posture(rm, {h: (up[h], rot[h]) for h in hands}), kp=60.0, kd=2.0)
    for a, b in ((up, out), (out, press)):
        for k in range(1, 11):
            q = _posture(rm, {h: (a[h] + k / 10 * (b[h] - a[h]), rot[h]) for h in hands})
            t = _run(be, inst, 0.05, q_arm=q, kp=60.0 if b is out else kp, kd=2.0 if b is out else kd, t0=t)
    _run(be, inst, 0.5, q_arm=q, kp=kp, kd=kd, t0=t)


def test_a_squeeze_above_the_crush_force_crushes_the_carton(rm):
    """Joint PD holding both palm surfaces 4 cm inside the faces presses ~45 N (the 5 N·m wrists
    cap what a palm can push sideways at about that): with the crush force set to 30 N for the
    test the carton is crushed (a failure naming the force); a squeeze 1.5 cm deep with soft PD is not."""
    import dataclasses

    from kpid.sim.tasks.box_lift import BoxLiftInstance

    for depth, kp, crushed in ((0.04, 120.0, True), (0.015, 40.0, False)):
        p = dataclasses.replace(B.BoxParams.draw(2), crush_force_n=30.0)
        inst = BoxLiftInstance(p)
        be = _backend(inst)
        _squeeze(rm, inst, be, depth, kp=kp, kd=3.0 if crushed else 1.0)
        st = inst.status(be, 2.6)
        if crushed:
            assert st.failed and "crushed" in st.reason and "> 30 N" in st.reason and inst.max_force.min() > 30.0
        else:
            assert not st.failed and 0.0 < inst.force.max() < 30.0, inst.force


def test_success_needs_the_carton_clear_of_the_table_for_the_whole_hold():
    """The lift is sent at t = 1 s; the carton is then carried up 5 cm by setting its pose: success
    at the end of the hold (t = 1 + 3 + 3 s), with stages 2/4 (no approach, no grasp happened). A
    carton left on its table fails when the hold starts ("not lifted")."""
    for lift in (True, False):
        inst = get_task("box_lift").instance(6)
        be = _backend(inst)
        inst.contract(be)
        inst.revise(be, 0.5)
        inst.revise(be, 1.0)  # the lift stage is sent at t = 1 s
        ids = inst._need()
        z0 = be.mj_data.qpos[ids.free_q + 2]

        def carry(t, ids=ids, z0=z0, lift=lift, be=be):
            if lift and t > 1.2 * NS:
                d = be.mj_data
                d.qpos[ids.free_q + 2] = z0 + 0.05
                d.qvel[ids.free_v:ids.free_v + 6] = 0.0
                mujoco.mj_forward(be.mj_model, d)

        end = 1.0 + LIFT_S + HOLD_S
        statuses = []
        t = 0
        while t < (end + 0.1) * NS:
            t = _run(be, inst, 0.1, each=carry, t0=t)
            st = inst.status(be, t * 1e-9)
            statuses.append((t * 1e-9, st))
            if st.done:
                break
        t_s, st = statuses[-1]
        if lift:
            assert st.success and st.metrics["lifted"] and st.metrics["hold_clearance_min_m"] > 0.04
            assert t_s >= end - 1e-9 and st.progress == pytest.approx(2 / 4)
            assert not any(s.done for _, s in statuses[:-1])
        else:
            assert st.failed and "not lifted" in st.reason and not st.metrics["lifted"]
            assert 1.0 + LIFT_S - 1e-9 <= t_s <= 1.0 + LIFT_S + 0.11


# -- box_transport ----------------------------------------------------------------------------------


def test_transport_places_table_b_behind_and_lower_and_the_stages_go_in_order():
    from kpid.sim.tasks.box_transport import BoxTransportInstance

    inst = get_task("box_transport").instance(3)
    assert isinstance(inst, BoxTransportInstance) and inst.p.mass == "light"
    be = _backend(inst)
    ids = inst._need()
    assert be.mj_model.body_pos[ids.table["b"]][0] < -0.3 < 0.3 < be.mj_model.body_pos[ids.table["a"]][0]
    assert inst.table_top["a"] - inst.table_top["b"] == pytest.approx(inst.p.table_b_drop_m)
    t = 0.0
    names = [inst.contract(be).id.rsplit("-", 1)[1]]
    while True:
        t += 1.0
        c = inst.revise(be, t)
        if c is None:
            break
        names.append(c.id.rsplit("-", 1)[1])
    assert names == ["approach", "press", "lift", "turn", "squat", "place", "release"]


def test_the_stand_in_tracker_turns_the_body_180_and_squats_10_cm_on_command():
    """The turn and squat stages command the tracker's base path: with the arms PD-held the body
    turns 180° in place (its feet step) and squats 10 cm, upright."""
    from kpid.sim.tasks import box_transport as BT

    inst = get_task("box_transport").instance(0)
    be = _backend(inst)
    inst.contract(be)
    inst.revise(be, 0.0)  # press and lift: nothing moves, the arms are held
    inst.revise(be, 0.0)
    assert inst.revise(be, 0.5).id.endswith("-turn")  # the turn: base path from t = 0.5 s
    t = _run(be, inst, 0.5 + BT.TURN_START_S + BT.TURN_S + 0.5)
    assert abs(math.degrees(BT._wrap(inst._yaw(be) - inst.yaw0))) == pytest.approx(180.0, abs=3.0)
    inst.lost = ""  # no carton is carried in this test (it stays on table A, which would end the stages)
    assert inst.revise(be, t * 1e-9).id.endswith("-squat")
    _run(be, inst, BT.SQUAT_S + 0.5, t0=t)
    R, p = inst.pelvis_frame(be)
    assert inst._pelvis_z0 - p[2] == pytest.approx(BT.SQUAT_M, abs=0.01) and R[2, 2] > math.cos(0.1)
    assert not inst.robot_fell(be)


def test_transport_succeeds_only_with_the_carton_resting_on_table_b_and_released():
    """The carton is moved onto table B (set pose) and the release is sent: placed after the
    release and 0.5 s of rest, success; left on table A instead: a failure (the carton is back on
    table A after the lift)."""
    from kpid.sim.tasks import box_transport as BT

    for onto_b in (True, False):
        inst = get_task("box_transport").instance(8)
        be = _backend(inst)
        inst.contract(be)
        ids = inst._need()
        if onto_b:
            d = be.mj_data
            d.qpos[ids.free_q] = be.mj_model.body_pos[ids.table["b"]][0]
            d.qpos[ids.free_q + 2] = inst.table_top["b"] + 0.5 * inst.p.box_height_m + 0.002
            d.qvel[ids.free_v:ids.free_v + 6] = 0.0
            mujoco.mj_forward(be.mj_model, d)
        inst.stage = 6
        inst.revise(be, 0.2)  # the release is sent at t = 0.2 s
        t, st = 0, None
        while t < 5.0 * NS:
            t = _run(be, inst, 0.1, t0=t)
            st = inst.status(be, t * 1e-9)
            if st.done:
                break
        if onto_b:
            assert st.success and st.metrics["placed"] and t * 1e-9 >= 0.2 + BT.RELEASE_S + BT.SETTLED_S - 1e-9
            assert st.progress == pytest.approx(1 / 5)
        else:
            assert st.failed and not st.success and "table A" in st.reason


def test_transport_counts_a_carton_held_off_the_tables_whatever_its_height():
    """After the squat the carried carton is lower than table A's top: held by both palms and
    touching no table it still counts as held clear (the first controller run found the check
    comparing its height with table A instead)."""
    inst = get_task("box_transport").instance(1)
    be = _backend(inst)
    ids = inst._need()
    d = be.mj_data
    d.qpos[ids.free_q:ids.free_q + 2] = (0.0, 0.7)  # beside the robot, off both tables' footprints
    d.qpos[ids.free_q + 2] = inst.table_top["a"] - 0.05 + 0.5 * inst.p.box_height_m  # 5 cm lower than table A
    mujoco.mj_forward(be.mj_model, d)
    inst.update(be, 0.0)
    assert inst.clearance(be, "a") < 0.0 and not any(inst.on.values())
    inst.force[:] = (20.0, 20.0)  # as if both palms pressed it
    assert inst._held_clear(be)
    inst.on["b"] = True
    assert not inst._held_clear(be)


def test_the_release_targets_a_point_outside_the_detected_face_wherever_the_reference_is():
    """The release's palm targets (pelvis frame) are 8 cm outside each detected face along its
    outward normal and 3 cm above the palm's observed position, not 8 cm from the hand's reference
    (which the press leaves 10 cm inside the face); without specs."""
    from kpid.sim.tasks import box_transport as BT

    inst = get_task("box_transport").instance(5)
    be = _backend(inst)
    inst.contract(be)
    c = inst.cmd.release(be, "release", BT.RELEASE_OUT_M, BT.RELEASE_UP_M, BT.RELEASE_S)
    assert c.specs == []
    f = inst.cmd.faces
    R, p_pel = inst.pelvis_frame(be)
    for h in ("left", "right"):
        m = getattr(c.motions, h)
        assert m.frame == "pelvis" and m.target_pos_m is not None and m.offset_m is None
        target = np.asarray(m.target_pos_m)
        n = f.normal[h]
        # 8 cm outside the face, plus what the 3 cm up adds along a tilted normal
        assert float((target - f.centre[h]) @ n) == pytest.approx(-BT.RELEASE_OUT_M + BT.RELEASE_UP_M * n[2], abs=1e-9)
        palm = R.T @ (inst.palm_pos(be, h) - p_pel)
        lateral = (target - palm) - float((target - palm) @ n) * n  # the move off the normal: the lift only
        assert lateral == pytest.approx(BT.RELEASE_UP_M * (np.array([0.0, 0.0, 1.0]) - n[2] * n), abs=1e-9)
