"""Issue 15 §1–§2: contracts cost a bounded time to compile, and absurd contracts are rejected.

§1: the waypoints core's nearest-point grid no longer grows with the path's duration (a 3600 s
path built 360,001 points in 3.6 s inside the 500 Hz tick). §2: the acceptance limits of
:mod:`kpid.wire.limits` reject, naming the field, what the robot cannot or must not do, while every
task's own contracts are still accepted.
"""

from __future__ import annotations

import msgspec
import numpy as np

from kpid.kernel.motion.waypoints import GRID_MAX_POINTS, WaypointsCore
from kpid.kernel.plan import compile_contract
from kpid.wire import Contract

WPDOS = {"id": "wpdos", "motions": {"right": {"type": "waypoints", "frame": "pelvis", "waypoints": [
    {"pos_m": [0.3, -0.15, -0.1], "time_s": 1.0}, {"pos_m": [0.3, -0.15, -0.08], "time_s": 3600.0}]}}, "specs": []}


def _compile(d: dict):
    palms = {"right": (np.array([0.25, -0.2, -0.05]), np.eye(3)), "left": (np.array([0.25, 0.2, -0.05]), np.eye(3))}
    frames = {"world": (np.eye(3), np.zeros(3)), "pelvis": (np.eye(3), np.zeros(3))}
    return compile_contract(msgspec.convert(d, Contract), palms, frames, 0.0)


def test_waypoints_grid_is_bounded_whatever_the_duration():
    # the grid's size, not a wall time, is what bounds the compile (tools/bench_compile.py times it)
    plan = _compile(WPDOS)  # bypasses validation: the core must stay cheap even so
    core = plan.cores["right"]
    assert len(core.grid_s_list) == GRID_MAX_POINTS  # was 360,001 points for this 3600 s path
    # the coarse grid still finds the nearest point: the palm at the path's 1800 s point
    s = 1800.0
    assert abs(core.direction_phase(core.sample(s).pos, s) - s) < 1.0


def test_waypoints_grid_matches_sample():
    rng = np.random.default_rng(1)
    wps = [(rng.normal(size=3) * 0.2, None, t) for t in np.cumsum(rng.uniform(0.05, 3.0, 6))]
    c = WaypointsCore(np.zeros(3), np.eye(3), wps)
    ref = np.array([c.sample(float(x)).pos for x in c.grid_s_list])
    assert np.allclose(ref, c._grid_p, atol=1e-12, rtol=0)


# -- §2: acceptance limits ---------------------------------------------------------------------------

import pytest

from kpid.config import load_config
from kpid.wire import accept_contract, check_contract, encode, validate_contract
from kpid.wire import limits as L
from kpid.wire.validate import validate_reference

SAFETY = load_config().safety


def _line(**kw):
    m = {"type": "line", "frame": "pelvis", "target_pos_m": [0.3, -0.2, 0.0], "speed_m_s": 0.1}
    m.update(kw)
    return {"id": "t", "motions": {"right": m}, "specs": []}


def _circle(**kw):
    m = {"type": "circle", "frame": "pelvis", "centre_m": [0.3, -0.2, 0.0], "axis": [1.0, 0.0, 0.0],
         "revolutions": 1.0, "rate_rad_s": 1.0}
    m.update(kw)
    return {"id": "t", "motions": {"right": m}, "specs": []}


def _band(lo, hi):
    c = _line()
    c["specs"] = [{"hand": "right", "space": "translational", "requirement": "constrained",
                   "direction": {"kind": "axis", "frame": "pelvis", "axis": [1.0, 0.0, 0.0]},
                   "force_range": [lo, hi], "channels": ["feedforward"]}]
    return c


ABSURD = {
    "wpdos": (WPDOS, "motions.right.waypoints[1].time_s"),
    "line to x = 9.9 m": (_line(target_pos_m=[9.9, -0.2, 0.0]), "motions.right.target_pos_m"),
    "hold at -9.9 m": ({"id": "t", "motions": {"right": {"type": "hold", "frame": "pelvis",
                        "target_pos_m": [-9.9, 0.0, 0.0]}}, "specs": []}, "motions.right.target_pos_m"),
    "circle centred 15 m away": (_circle(centre_m=[15.0, 0.0, 0.0], radius_m=0.1), None),  # |x| > 10: schema
    "circle centred 5 m away": (_circle(centre_m=[5.0, 0.0, 0.0], radius_m=0.1), "motions.right.centre_m"),
    "1.5 m circle at 10 rad/s": (_circle(radius_m=1.5, rate_rad_s=10.0), "motions.right.rate_rad_s"),
    "[500, 500] N band": (_band(500.0, 500.0), "specs[0].force_range[0]"),
    "[10, 200] N band": (_band(10.0, 200.0), "specs[0].force_range[1]"),
    "timeout_s 5e-324": ({**_line(), "timeout_s": 5e-324}, "timeout_s"),
    "duration_s 1e-3": ({**_line(), "duration_s": 1e-3}, "duration_s"),
    "line speed 1e-300": (_line(speed_m_s=1e-300), "motions.right.speed_m_s"),
    "line speed 1.9 m/s": (_line(speed_m_s=1.9), "motions.right.speed_m_s"),
    "line duration 1e-4 s": (_line(speed_m_s=None, duration_s=1e-4), "motions.right.duration_s"),
    "line duration 3000 s": (_line(speed_m_s=None, duration_s=3000.0), "motions.right.duration_s"),
    "offset 0.5 m in 0.1 s": (_line(target_pos_m=None, offset_m=[0.5, 0.0, 0.0], speed_m_s=None, duration_s=0.1),
                              "motions.right.duration_s"),
    "waypoints at 1e-300 m/s": ({"id": "t", "motions": {"right": {"type": "waypoints", "frame": "pelvis", "waypoints": [
        {"pos_m": [0.3, -0.15, -0.1], "speed_m_s": 1e-300}]}}, "specs": []}, "motions.right.waypoints[0].speed_m_s"),
    "waypoints 0.7 m at 1e-3 m/s": ({"id": "t", "motions": {"right": {"type": "waypoints", "frame": "pelvis", "waypoints": [
        {"pos_m": [0.3, -0.15, -0.1], "speed_m_s": 1e-3}, {"pos_m": [0.3, -0.15, 0.6], "speed_m_s": 1e-3}]}},
        "specs": []}, "motions.right.waypoints[1].speed_m_s"),
    "waypoints 0.5 m in 0.1 s": ({"id": "t", "motions": {"right": {"type": "waypoints", "frame": "pelvis", "waypoints": [
        {"pos_m": [0.3, -0.15, -0.1], "time_s": 1.0}, {"pos_m": [0.3, -0.15, 0.4], "time_s": 1.1}]}},
        "specs": []}, "motions.right.waypoints[1].time_s"),
    "circle taking 1e4 s": (_circle(revolutions=100.0, rate_rad_s=0.05), "motions.right.rate_rad_s"),
}


@pytest.mark.parametrize("name", list(ABSURD))
def test_absurd_contract_is_rejected_naming_its_field(name):
    c, field = ABSURD[name]
    got, reply = accept_contract(encode(c), SAFETY)
    assert got is None, f"{name}: accepted"
    paths_ = [e.path for e in reply.errors]
    if field is not None:
        assert field in paths_, (name, [(e.path, e.reason) for e in reply.errors])


def test_config_limits_need_the_config():
    # without the [safety] table the speed and wrench limits are not applied (the others are)
    assert validate_contract(_band(500.0, 500.0)) == []
    assert validate_contract(_circle(radius_m=0.5, rate_rad_s=4.0)) == []
    assert [e.path for e in validate_contract(_band(500.0, 500.0), SAFETY)] == ["specs[0].force_range[0]",
                                                                                "specs[0].force_range[1]"]


def test_streamed_target_out_of_reach_is_rejected():
    r = {"seq": 1, "hand": "right", "frame": "pelvis", "pos_m": [5.0, 0.0, 0.0], "quat_wxyz": [1.0, 0.0, 0.0, 0.0]}
    errs = validate_reference(r)
    assert [e.path for e in errs] == ["pos_m"] and "reach" in errs[0].reason
    assert validate_reference({**r, "pos_m": [0.3, -0.2, 0.0]}) == []


def test_limits_reasonable_values():
    assert L.TIME_MIN_S < 0.05 and L.MOTION_DURATION_MAX_S <= L.DURATION_MAX_S and L.SPEED_MIN_M_S <= 1e-3
    assert 0.76 < L.REACH_RADIUS_M < L.POS_MAX_M


# -- every task's contracts still pass --------------------------------------------------------------


def _task_contracts(name: str, seed: int):
    from kpid.backend.mujoco_backend import MujocoBackend
    from kpid.sim.tasks import get_task

    cfg = load_config()
    inst = get_task(name).instance(seed)
    be = MujocoBackend(cfg.model_path(), cfg.sim, scene=inst.scene_path, palms=dict(cfg.model.palms))
    be.reset(q_motor_init=inst.initial_q_motor())
    inst.setup(be)
    cs = [inst.contract(be)]
    for t in (1.0, 4.0, 7.5, 13.0, 22.0):
        c = inst.revise(be, t)
        if c is not None:
            cs.append(c)
    return cs


@pytest.mark.parametrize("name", ["winch", "box_lift", "box_transport", "drawer", "writing"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_task_contracts_pass_the_limits(name, seed):
    cs = _task_contracts(name, seed)
    assert len(cs) >= 1
    for c in cs:
        assert validate_contract(c, SAFETY) == [], c.id
        check_contract(c, SAFETY)


@pytest.mark.parametrize("seed", [0, 1])
def test_door_contracts_pass_the_limits(seed):
    import test_door_scene as TD  # the door's eight stages with the world placed as planned

    cs = TD._stages(seed, reach=False)[2]
    assert len(cs) == 8
    for c in cs:
        assert validate_contract(c, SAFETY) == [], c.id


# -- §2 leftovers: circles without a radius, torque bands, the min-jerk peak, `kpid send` ---------


def _paths(c, safety=SAFETY):
    return [e.path for e in validate_contract(c, safety)]


def test_circle_without_radius_in_a_palm_frame_is_checked_with_its_known_radius():
    # in a palm frame the palm starts at the origin: the radius from geometry is the origin's
    # distance to the axis line, known at validation
    on_axis = _circle(frame="right_palm", centre_m=[0.0, 0.0, 0.2], axis=[0.0, 0.0, 1.0])
    errs = validate_contract(on_axis, SAFETY)
    assert [e.path for e in errs] == ["motions.right.centre_m"] and "passes through the palm" in errs[0].reason
    far = _circle(frame="right_palm", centre_m=[0.0, 1.6, 0.0], axis=[0.0, 0.0, 1.0])
    errs = validate_contract(far, SAFETY)
    assert [e.path for e in errs] == ["motions.right.centre_m"] and "1.6 m" in errs[0].reason
    fast = _circle(frame="right_palm", centre_m=[0.0, 0.5, 0.0], axis=[0.0, 0.0, 1.0], rate_rad_s=4.0)
    errs = validate_contract(fast, SAFETY)
    assert [e.path for e in errs] == ["motions.right.rate_rad_s"] and "2 m/s" in errs[0].reason
    assert _paths({**fast, "motions": {"right": {**fast["motions"]["right"], "rate_rad_s": 2.0}}}) == []


def test_circle_without_radius_in_a_body_frame_is_rejected_when_even_its_smallest_radius_is_too_fast():
    # the axis 0.96 m from the pelvis origin: a palm (<= 0.76 m from it) is >= 0.2 m from the axis
    c = _circle(centre_m=[0.0, -0.96, 0.0], axis=[1.0, 0.0, 0.0], rate_rad_s=8.0)
    errs = validate_contract(c, SAFETY)
    assert [e.path for e in errs] == ["motions.right.rate_rad_s"] and "at least 0.2 m" in errs[0].reason
    assert _paths({**c, "motions": {"right": {**c["motions"]["right"], "rate_rad_s": 7.0}}}) == []
    # an axis near the palm says nothing: the winch's circle at its rate is accepted
    assert _paths(_circle(rate_rad_s=8.0)) == []


def test_torque_band_beyond_what_the_wrist_motors_hold_is_rejected():
    c = _band(None, 5.0)
    c["specs"][0]["space"] = "rotational"
    assert _paths(c, None) == []
    c["specs"][0]["force_range"] = [-30.0, 27.0]
    errs = validate_contract(c)  # always applied, with or without the safety table
    assert [e.path for e in errs] == ["specs[0].force_range[0]", "specs[0].force_range[1]"]
    assert "wrist" in errs[0].reason and "-30" in errs[0].reason


def test_palm_torque_bound_is_what_the_model_s_wrist_motors_give():
    from kpid.robot_model import RobotModel

    rm = RobotModel.from_config(load_config())
    wrist = [i for i, n in enumerate(rm.motor_joint_names) if n.startswith("right_wrist")]
    lim = np.asarray(rm.torque_limit_motor)[wrist]
    assert len(wrist) == 3
    assert float(np.linalg.norm(lim)) <= L.PALM_TORQUE_MAX_NM <= 1.05 * float(np.linalg.norm(lim))


def test_line_speed_limit_applies_to_the_min_jerk_peak():
    # 1.0 m/s mean peaks at 1.875 m/s, above the 1.5 m/s limit; 0.8 m/s peaks at exactly 1.5
    errs = validate_contract(_line(speed_m_s=1.0), SAFETY)
    assert [e.path for e in errs] == ["motions.right.speed_m_s"] and "1.88 m/s" in errs[0].reason
    assert _paths(_line(speed_m_s=0.8)) == []
    off = _line(target_pos_m=None, offset_m=[0.3, 0.0, 0.0], speed_m_s=None, duration_s=0.3)  # 1 m/s mean
    assert _paths(off) == ["motions.right.duration_s"]
    assert _paths({**off, "motions": {"right": {**off["motions"]["right"], "duration_s": 0.4}}}) == []


def test_send_checks_locally_with_the_default_safety_limits_without_a_config(monkeypatch, capsys):
    import argparse

    from kpid.commands import send
    from kpid.errors import MissingFileError

    def missing(path=None, **kw):
        raise MissingFileError("/nowhere/sim.toml", "", "configuration file not found")

    monkeypatch.setattr("kpid.config.load_config", missing)
    safety, note = send.local_safety(None)
    assert safety.max_palm_speed_m_s == 1.5 and "default [safety] limits" in note and "/nowhere/sim.toml" in note
    monkeypatch.setattr("sys.stdin", type("S", (), {"buffer": __import__("io").BytesIO(encode(_line(speed_m_s=1.0)))})())
    args = argparse.Namespace(file="-", json=False, no_local_check=False, config=None)
    assert send.run(args) == 1  # rejected locally, never sent (no daemon is needed)
    cap = capsys.readouterr()
    assert "default [safety] limits" in cap.err
    assert cap.out.startswith("rejected (checked locally with the default [safety] limits, not sent):")
    assert "motions.right.speed_m_s" in cap.out


def test_circle_with_a_radius_in_a_palm_frame_beyond_the_workspace_is_rejected():
    c = _circle(frame="right_palm", centre_m=[0.0, 1.0, 0.0], axis=[0.0, 0.0, 1.0], radius_m=1.2, rate_rad_s=0.5)
    errs = validate_contract(c)
    assert [e.path for e in errs] == ["motions.right.radius_m"] and "2.2 m" in errs[0].reason
    ok_ = _circle(frame="right_palm", centre_m=[0.0, 0.1, 0.0], axis=[0.0, 0.0, 1.0], radius_m=0.12)
    assert validate_contract(ok_, SAFETY) == []
