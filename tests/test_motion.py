"""Motion cores: start/end poses, phase derivatives, circle geometry, waypoints, streams."""

from __future__ import annotations

import math

import numpy as np
import pytest

from kpid.kernel.motion import (
    CircleCore,
    HoldCore,
    LineCore,
    MotionCoreError,
    StreamCore,
    WaypointsCore,
)
from kpid.kernel.motion.stream import ACCEPTED, FUTURE, OUT_OF_ORDER, STALE
from kpid.kernel.so3 import exp_so3, rot_x, rot_y, rot_z, rotation_error

R_A = rot_z(0.4) @ rot_x(-0.3)
R_B = rot_y(0.7) @ rot_z(-0.5)


def _cores():
    return {
        "line": LineCore([0.3, 0.2, 0.1], R_A, [0.45, 0.05, 0.25], R_B, 2.0),
        "circle_keep": CircleCore(
            [0.4, 0.2, 0.0], [0, 0, 1], [0.5, 0.2, 0.1], R_A, total_angle_rad=3.0, rate_rad_s=1.5
        ),
        "circle_turn_leadin": CircleCore(
            [0.4, 0.2, 0.0],
            [0.3, -0.2, 1.0],
            [0.5, 0.2, 0.1],
            R_A,
            radius=0.13,
            total_angle_rad=-5.0,
            rate_rad_s=2.0,
            keep_orientation=False,
        ),
        "waypoints": WaypointsCore(
            [0.0, 0.0, 0.0],
            R_A,
            [([0.1, 0.0, 0.0], None, 1.0), ([0.1, 0.1, 0.05], R_B, 2.0), ([0.0, 0.1, 0.1], None, 3.5)],
        ),
    }


def _fd(core, s, d=1e-5):
    a, b = core.sample(s - d), core.sample(s + d)
    dpos = (b.pos - a.pos) / (2 * d)
    omega = rotation_error(b.rot, a.rot) / (2 * d)
    return dpos, omega


@pytest.mark.parametrize("name", list(_cores()))
def test_phase_derivatives_match_finite_differences(name):
    """dpos_ds and omega_ds (world frame, dR/ds = [ω]x R) equal central differences of sample(s)."""
    core = _cores()[name]
    for s in np.linspace(0.01, core.s_end - 0.01, 37):
        smp = core.sample(float(s))
        dpos, omega = _fd(core, float(s))
        scale = 1.0 + np.abs(dpos).max()
        assert np.allclose(smp.dpos_ds, dpos, atol=1e-6 * scale), (name, s)
        assert np.allclose(smp.omega_ds, omega, atol=1e-6 * (1.0 + np.abs(omega).max())), (name, s)


@pytest.mark.parametrize("name", list(_cores()))
def test_rotations_are_rotations_and_velocity_is_zero_at_the_ends(name):
    """Every sampled orientation is orthonormal; the reference starts and ends at rest."""
    core = _cores()[name]
    for s in np.linspace(0.0, core.s_end, 23):
        R = core.sample(float(s)).rot
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-9)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-9)
    for s in (0.0, core.s_end, core.s_end + 1.0, -1.0):
        smp = core.sample(s)
        assert np.allclose(smp.dpos_ds, 0.0) and np.allclose(smp.omega_ds, 0.0)


def test_line_starts_and_ends_at_its_poses_with_min_jerk_midpoint():
    """Line: start pose at s=0, target at s_end, halfway at s_end/2 (symmetric min-jerk)."""
    p0, p1 = np.array([0.3, 0.2, 0.1]), np.array([0.45, 0.05, 0.25])
    core = LineCore(p0, R_A, p1, R_B, 2.0)
    assert core.s_end == 2.0
    assert np.allclose(core.sample(0.0).pos, p0) and np.allclose(core.sample(0.0).rot, R_A)
    assert np.allclose(core.sample(2.0).pos, p1) and np.allclose(core.sample(2.0).rot, R_B)
    mid = core.sample(1.0)
    assert np.allclose(mid.pos, 0.5 * (p0 + p1))
    # SLERP: halfway rotation is exp(w/2) R_A
    w = rotation_error(R_B, R_A)
    assert np.allclose(mid.rot, exp_so3(0.5 * w) @ R_A, atol=1e-12)
    # peak speed of min-jerk is 1.875 x the mean speed
    assert np.linalg.norm(mid.dpos_ds) == pytest.approx(1.875 * np.linalg.norm(p1 - p0) / 2.0)
    assert np.allclose(core.tangent(0.0), (p1 - p0) / np.linalg.norm(p1 - p0))


def test_line_target_rot_none_keeps_orientation_and_zero_translation_has_no_tangent():
    """target_rot=None holds the start orientation; a rotation-only line has tangent None."""
    core = LineCore([0, 0, 0], R_A, [0.1, 0, 0], None, 1.0)
    assert all(np.allclose(core.sample(s).rot, R_A) for s in (0.0, 0.3, 1.0))
    rot_only = LineCore([0, 0, 0], R_A, [0, 0, 0], R_B, 1.0)
    assert rot_only.tangent(0.5) is None


def test_line_from_speed_takes_distance_over_speed():
    """from_speed: duration = distance / speed (and angle / angular speed if that is longer)."""
    core = LineCore.from_speed([0, 0, 0], np.eye(3), [0.3, 0.4, 0.0], speed_m_s=0.1)
    assert core.s_end == pytest.approx(5.0)
    slow_turn = LineCore.from_speed(
        [0, 0, 0], np.eye(3), [0.01, 0, 0], rot_z(1.0), speed_m_s=0.1, angular_speed_rad_s=0.5
    )
    assert slow_turn.s_end == pytest.approx(2.0)


def test_line_rejects_bad_parameters():
    """A moving line needs duration > 0; rotations must be rotations; speeds positive."""
    with pytest.raises(MotionCoreError):
        LineCore([0, 0, 0], np.eye(3), [0.1, 0, 0], None, 0.0)
    with pytest.raises(MotionCoreError):
        LineCore([0, 0, 0], 2 * np.eye(3), [0.1, 0, 0], None, 1.0)
    with pytest.raises(MotionCoreError):
        LineCore.from_speed([0, 0, 0], np.eye(3), [0.1, 0, 0], speed_m_s=0.0)
    assert LineCore([0, 0, 0], np.eye(3), [0, 0, 0], None, 0.0).sample(0.0).pos.tolist() == [0, 0, 0]


def test_hold_core_is_constant_and_has_no_tangent():
    """Hold: the same pose at every phase, zero derivatives, never done, no tangent."""
    core = HoldCore([0.1, 0.2, 0.3], R_A)
    assert core.s_end == math.inf
    for s in (0.0, 1.0, 1e6):
        smp = core.sample(s)
        assert np.allclose(smp.pos, [0.1, 0.2, 0.3]) and np.allclose(smp.rot, R_A)
        assert not smp.dpos_ds.any() and not smp.omega_ds.any()
    assert core.tangent(3.0) is None


def test_circle_keeps_radius_and_centre_distance_and_covers_total_angle():
    """Circle (radius from geometry): constant radius and centre distance; the swept angle
    (unwrapped) equals total_angle; revolutions = angle / 2π; ends where expected."""
    centre, axis = np.array([0.4, 0.2, 0.0]), np.array([0.0, 0.0, 1.0])
    p0 = np.array([0.5, 0.2, 0.1])
    core = CircleCore(centre, axis, p0, R_A, total_angle_rad=2.5 * 2 * math.pi, rate_rad_s=3.0)
    assert core.revolutions == pytest.approx(2.5)
    assert core.radius == pytest.approx(0.1)
    foot = np.array([0.4, 0.2, 0.1])
    angles = []
    for s in np.linspace(0.0, core.s_end, 2001):
        q = core.sample(float(s)).pos
        assert np.linalg.norm(q - foot) == pytest.approx(0.1, abs=1e-12)
        assert np.linalg.norm(q - centre) == pytest.approx(np.linalg.norm(p0 - centre), abs=1e-12)
        angles.append(math.atan2(q[1] - foot[1], q[0] - foot[0]))
    swept = np.unwrap(angles)[-1] - angles[0]
    assert swept == pytest.approx(2.5 * 2 * math.pi, abs=1e-9)
    end = core.sample(core.s_end).pos
    assert np.allclose(end, foot + 0.1 * np.array([-1.0, 0.0, 0.0]), atol=1e-12)  # half a turn past 2
    assert np.allclose(core.sample(0.0).pos, p0)


def test_circle_duration_and_rate_ramps():
    """Duration = angle / rate + ramp_s; the rate ramps from 0 and the reference velocity has
    no jump (steps of 1 ms change it by a small amount); cruise rate equals rate_rad_s."""
    core = CircleCore([0, 0, 0], [0, 0, 1], [0.2, 0, 0], np.eye(3), total_angle_rad=6.0, rate_rad_s=2.0,
                      ramp_s=0.5)
    assert core.s_end == pytest.approx(3.5)
    assert core.angle_at(0.0) == (0.0, 0.0)
    assert core.angle_at(1.5)[1] == pytest.approx(2.0)
    r, w, Tr, dt = 0.2, 2.0, 0.5, 0.001
    a_max = r * 1.5 * w / Tr + r * w * w  # tangential (peak ψ'' of the smoothstep ramp) + centripetal
    prev = core.sample(0.0).dpos_ds
    for s in np.arange(dt, core.s_end, dt):
        cur = core.sample(float(s)).dpos_ds
        assert np.linalg.norm(cur - prev) <= a_max * dt * (1 + 1e-6)
        prev = cur
    short = CircleCore([0, 0, 0], [0, 0, 1], [0.2, 0, 0], np.eye(3), total_angle_rad=0.3, rate_rad_s=2.0)
    assert short.s_end == pytest.approx(1.0)  # too short to reach the rate: two ramps
    assert short.angle_at(short.s_end)[0] == pytest.approx(0.3)
    assert max(short.angle_at(float(s))[1] for s in np.linspace(0, 1, 101)) <= 2.0


def test_circle_rotation_sense_follows_axis_by_right_hand_rule():
    """About +z, starting on +x, the point first moves towards +y; about −z towards −y;
    a negative total angle reverses the sense."""
    up = CircleCore([0, 0, 0], [0, 0, 1], [0.2, 0, 0], np.eye(3), total_angle_rad=1.0)
    down = CircleCore([0, 0, 0], [0, 0, -1], [0.2, 0, 0], np.eye(3), total_angle_rad=1.0)
    neg = CircleCore([0, 0, 0], [0, 0, 1], [0.2, 0, 0], np.eye(3), total_angle_rad=-1.0)
    assert up.sample(0.5).pos[1] > 0.01
    assert down.sample(0.5).pos[1] < -0.01
    assert neg.sample(0.5).pos[1] < -0.01
    assert np.allclose(up.tangent(0.0), [0, 1, 0])
    assert np.allclose(down.tangent(0.0), [0, -1, 0])


def test_circle_tangent_is_unit_perpendicular_to_radius_and_along_velocity():
    """Tangent is unit, ⊥ to the radial vector, ⊥ to the axis and parallel to dpos_ds."""
    core = CircleCore([0.1, 0, 0], [0, 1, 1], [0.3, 0.1, -0.1], R_A, total_angle_rad=4.0, rate_rad_s=1.0)
    axis = np.array([0, 1, 1]) / math.sqrt(2)
    for s in np.linspace(0.0, core.s_end, 41):
        s = float(s)
        t = core.tangent(s)
        q = core.sample(s).pos
        radial = q - core.foot
        assert np.linalg.norm(t) == pytest.approx(1.0)
        assert abs(t @ radial) < 1e-12 and abs(t @ axis) < 1e-12
        v = core.sample(s).dpos_ds
        if np.linalg.norm(v) > 1e-9:
            assert np.allclose(t, v / np.linalg.norm(v))
        hint = core.normal_hint(s)
        assert np.allclose(hint, -radial / np.linalg.norm(radial))


def test_circle_orientation_modes():
    """keep_orientation holds start_rot; otherwise the palm turns with the crank (Rot(axis, ψ) R0)."""
    keep = CircleCore([0, 0, 0], [0, 0, 1], [0.2, 0, 0], R_A, total_angle_rad=2.0)
    turn = CircleCore([0, 0, 0], [0, 0, 1], [0.2, 0, 0], R_A, total_angle_rad=2.0, keep_orientation=False)
    assert np.allclose(keep.sample(keep.s_end).rot, R_A)
    assert np.allclose(turn.sample(turn.s_end).rot, rot_z(2.0) @ R_A)


def test_circle_radius_lead_in_blends_onto_the_given_radius():
    """A given radius different from the start's distance: starts exactly at start_pos, reaches the
    radius by the end of the start ramp (same angle of the start point), then keeps it."""
    core = CircleCore([0, 0, 0], [0, 0, 1], [0.2, 0, 0], np.eye(3), radius=0.25, total_angle_rad=6.0,
                      rate_rad_s=2.0, ramp_s=0.5)
    assert np.allclose(core.sample(0.0).pos, [0.2, 0, 0])
    r = [np.linalg.norm(core.sample(float(s)).pos[:2]) for s in np.linspace(0, core.s_end, 301)]
    assert np.all(np.diff(r[:60]) >= -1e-12)  # monotone lead-in
    for s in np.linspace(0.5, core.s_end, 50):
        assert np.linalg.norm(core.sample(float(s)).pos[:2]) == pytest.approx(0.25, abs=1e-12)
    assert core.tangent(0.0) is not None and np.linalg.norm(core.tangent(0.1)) == pytest.approx(1.0)


def test_circle_rejects_start_on_axis_and_zero_angle():
    """A start on the axis has no angle; a zero total angle is no motion."""
    with pytest.raises(MotionCoreError):
        CircleCore([0, 0, 0], [0, 0, 1], [0, 0, 0.3], np.eye(3), total_angle_rad=1.0)
    with pytest.raises(MotionCoreError):
        CircleCore([0, 0, 0], [0, 0, 1], [0.2, 0, 0], np.eye(3), total_angle_rad=0.0)
    with pytest.raises(MotionCoreError):
        CircleCore([0, 0, 0], [0, 0, 0], [0.2, 0, 0], np.eye(3), total_angle_rad=1.0)


def test_waypoints_pass_through_waypoints_at_their_times():
    """Waypoints: at each time_s the pose is the waypoint's; rot None keeps the previous rotation;
    s_end is the last time; velocity is continuous at the interior waypoints (no stop)."""
    wps = [([0.1, 0.0, 0.0], None, 1.0), ([0.1, 0.1, 0.05], R_B, 2.0), ([0.0, 0.1, 0.1], None, 3.5)]
    core = WaypointsCore([0.0, 0.0, 0.0], R_A, wps)
    assert core.s_end == 3.5
    assert np.allclose(core.sample(0.0).pos, 0.0) and np.allclose(core.sample(0.0).rot, R_A)
    assert np.allclose(core.sample(1.0).pos, [0.1, 0, 0]) and np.allclose(core.sample(1.0).rot, R_A)
    assert np.allclose(core.sample(2.0).pos, [0.1, 0.1, 0.05]) and np.allclose(core.sample(2.0).rot, R_B)
    assert np.allclose(core.sample(3.5).pos, [0.0, 0.1, 0.1]) and np.allclose(core.sample(3.5).rot, R_B)
    for tk in (1.0, 2.0):
        a, b = core.sample(tk - 1e-9).dpos_ds, core.sample(tk + 1e-9).dpos_ds
        assert np.allclose(a, b, atol=1e-6)
        assert np.linalg.norm(a) > 0.01  # passes without stopping
    t0 = core.tangent(0.0)
    assert t0 is not None and np.linalg.norm(t0) == pytest.approx(1.0)
    assert np.allclose(t0, core.tangent(0.01), atol=0.05)  # the start tangent is the limit direction
    assert np.allclose(core.tangent(3.5), core.tangent(3.49), atol=0.05)


def test_waypoints_reject_bad_times():
    """Times must be > 0 and strictly increasing; the list must not be empty."""
    with pytest.raises(MotionCoreError):
        WaypointsCore([0, 0, 0], np.eye(3), [([0.1, 0, 0], None, 1.0), ([0.2, 0, 0], None, 1.0)])
    with pytest.raises(MotionCoreError):
        WaypointsCore([0, 0, 0], np.eye(3), [([0.1, 0, 0], None, 0.0)])
    with pytest.raises(MotionCoreError):
        WaypointsCore([0, 0, 0], np.eye(3), [])


def test_stream_moves_to_each_target_one_interval_behind_and_never_past_it():
    """Stream: each accepted target starts a straight segment from the reference at that time,
    lasting the interval since the previous target (or longer, by the speed bounds); the
    reference stops at the newest target with zero velocity (no extrapolation); before any push
    it holds the initial pose."""
    core = StreamCore(0.2, [0, 0, 0], np.eye(3), t0=10.0)
    assert core.s_end == math.inf and core.is_stream
    assert np.allclose(core.sample(0.05).pos, 0.0)
    assert core.push(10.02, [0.01, 0, 0], rot_z(0.02)) == ACCEPTED  # first: 0.01 m at 1 m/s, 0.02 rad at 3 rad/s
    assert np.allclose(core.sample(0.03).pos, [0.01, 0, 0])
    assert core.push(10.04, [0.02, 0, 0], rot_z(0.04)) == ACCEPTED
    # phase = t − t0; the segment from 10.04 to 10.06 (one 0.02 s interval)
    smp = core.sample(0.05)
    assert np.allclose(smp.pos, [0.015, 0, 0])
    assert np.allclose(smp.rot, rot_z(0.03))
    assert np.allclose(smp.dpos_ds, [0.5, 0, 0]) and np.allclose(smp.omega_ds, [0, 0, 1.0])
    assert np.allclose(core.tangent(0.05), [1, 0, 0])
    for s in (0.06, 0.07, 0.5):  # at the target, still: not past it
        far = core.sample(s)
        assert np.allclose(far.pos, [0.02, 0, 0]) and not far.dpos_ds.any()
    assert core.tangent(0.5) is None
    assert core.push(10.03, [1, 1, 1]) == OUT_OF_ORDER  # older than the newest: dropped
    assert np.allclose(core.sample(0.5).pos, [0.02, 0, 0])


def test_stream_drops_an_older_seq_and_counts_it():
    core = StreamCore(0.2, [0, 0, 0], np.eye(3), t0=0.0)
    assert core.push(0.10, [0.01, 0, 0], now=0.10, seq=5) == ACCEPTED
    assert core.push(0.12, [0.05, 0, 0], now=0.12, seq=4) == OUT_OF_ORDER  # newer time, older seq
    assert core.push(0.12, [0.05, 0, 0], now=0.12, seq=5) == OUT_OF_ORDER  # the same seq again
    assert core.n_dropped == {OUT_OF_ORDER: 2, STALE: 0, FUTURE: 0} and core.n_pushed == 1
    assert np.allclose(core.sample(1.0).pos, [0.01, 0, 0])
    assert core.push(0.14, [0.02, 0, 0], now=0.14, seq=6) == ACCEPTED


def test_stream_drops_stale_and_future_targets():
    """A target older than staleness_s on arrival (0.5 s, 2 s) or dated later than now +
    future_s (10 s) is dropped and counted; the reference does not move."""
    core = StreamCore(0.2, [0, 0, 0], np.eye(3), t0=0.0)
    assert core.push(4.5, [0.05, 0, 0], now=5.0, seq=1) == STALE
    assert core.push(3.0, [0.05, 0, 0], now=5.0, seq=2) == STALE
    assert core.push(15.0, [0.05, 0, 0], now=5.0, seq=3) == FUTURE
    assert core.n_dropped == {OUT_OF_ORDER: 0, STALE: 2, FUTURE: 1} and core.n_pushed == 0
    assert np.allclose(core.sample(6.0).pos, 0.0)
    assert core.push(5.01, [0.01, 0, 0], now=5.0, seq=4) == ACCEPTED  # within future_s (20 ms)
    assert core.push(4.9, [0.01, 0, 0], now=5.05, seq=5) == OUT_OF_ORDER  # older than the newest


def test_stream_step_gives_no_reference_beyond_the_target():
    """A 5 cm step streamed at 50 Hz (the same target repeated): the reference rises to 5 cm at
    no more than the speed bound and never goes past it (it used to extrapolate to 10 cm)."""
    core = StreamCore(0.2, [0, 0, 0], np.eye(3), t0=0.0)
    xs, t = [], 0.0
    for k in range(50):
        t = 0.02 * (k + 1)
        assert core.push(t, [0.05, 0, 0], now=t, seq=k) == ACCEPTED
        xs += [core.sample(t + dt).pos[0] for dt in np.linspace(0.0, 0.02, 9)]
    assert max(xs) <= 0.05 + 1e-12 and xs[-1] == pytest.approx(0.05)
    assert np.all(np.diff(xs) >= -1e-12)
    speeds = np.diff(xs) / (0.02 / 8)
    assert speeds.max() <= core.max_speed_m_s + 1e-9


def test_stream_far_target_moves_the_reference_at_most_the_bounded_step_and_speed():
    """A target 5 m away moves the reference at most max_step_m toward it, at most
    max_speed_m_s; a stream of such targets walks it no faster than the speed bound."""
    core = StreamCore(0.2, [0, 0, 0], np.eye(3), t0=0.0, max_step_m=0.1, max_speed_m_s=1.0)
    assert core.push(0.02, [5.0, 0, 0], now=0.02, seq=1) == ACCEPTED and core.n_limited == 1
    half = core.sample(0.07)  # 0.05 s into a 0.1 s segment
    assert np.allclose(half.pos, [0.05, 0, 0]) and np.allclose(half.dpos_ds, [1.0, 0, 0])
    assert np.allclose(core.sample(10.0).pos, [0.1, 0, 0])
    core = StreamCore(0.2, [0, 0, 0], np.eye(3), t0=0.0, max_step_m=0.1, max_speed_m_s=1.0)
    prev, t = 0.0, 0.0
    for k in range(100):
        t = 0.02 * (k + 1)
        core.push(t, [5.0, 0, 0], now=t, seq=k)
        for dt in (0.005, 0.01, 0.015, 0.02):
            x = core.sample(t + dt).pos[0]
            assert x - prev <= 1.0 * 0.005 + 1e-9
            prev = x
    assert prev <= 1.0 * (t + 0.02) + 1e-9 and prev < 5.0


def test_stream_reports_stale_after_staleness():
    """stale(t) is true once the newest target is older than staleness_s (kernel time)."""
    core = StreamCore(0.2, [0, 0, 0], np.eye(3), t0=1.0)
    assert not core.stale(1.1) and core.stale(1.21)
    core.push(1.3, [0.01, 0, 0])
    assert not core.stale(1.5) and core.stale(1.51)


@pytest.mark.parametrize("name", ["circle_keep", "circle_turn_leadin"])
def test_circle_phase_of_angle_inverts_the_rate_profile(name):
    """phase_of_angle(|ψ(s)|) = s on the start ramp, the cruise and the end ramp."""
    core = _cores()[name]
    for s in np.linspace(0.0, core.s_end, 57):
        psi, _ = core.angle_at(s)
        assert core.phase_of_angle(abs(psi)) == pytest.approx(s, abs=1e-7)


def test_circle_direction_phase_is_the_hands_angle_behind_the_reference():
    """A hand off the circle (radius and centre wrong by centimetres, as under a detector error)
    and 30° behind the reference gets the phase of its own angle about the axis; a hand ahead of
    the reference gets the reference's phase; the result is never ahead of s."""
    core = CircleCore([0.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -0.12], np.eye(3),
                      total_angle_rad=4 * 2 * math.pi, rate_rad_s=1.2)
    for s in (0.3, 2.0, 9.0, core.s_end - 0.2):
        psi, _ = core.angle_at(s)
        s_h = core.phase_of_angle(psi - math.radians(30.0)) if psi > math.radians(30.0) else 0.0
        p = core.sample(s_h).pos * 1.3 + np.array([0.0, 0.02, 0.0])  # off the circle, off the plane
        sd = core.direction_phase(p, s)
        assert sd == pytest.approx(s_h, abs=1e-6)
        assert sd <= s
    ahead = core.sample(2.5).pos
    assert core.direction_phase(ahead, 2.0) == 2.0


@pytest.mark.parametrize("search", ["waypoints_grid", "base_sampled"])
def test_direction_phase_finds_the_nearest_point_behind(search):
    """Waypoints' path-grid search and the base class's sampled search: a point just off the path
    at phase 1.7 gives ≈ 1.7 when the reference is at 2.2; neither looks ahead of s or further
    back than the window."""
    from kpid.kernel.motion.base import MotionCore

    core = _cores()["waypoints"]
    find = core.direction_phase if search == "waypoints_grid" else (lambda p, s: MotionCore.direction_phase(core, p, s))
    target = core.sample(1.7)
    off = np.cross(core.tangent(1.7), [0.0, 0.0, 1.0])
    p = target.pos + 0.003 * off / np.linalg.norm(off)
    assert find(p, 2.2) == pytest.approx(1.7, abs=0.01 if search == "base_sampled" else 1e-3)
    assert find(p, 1.5) == pytest.approx(1.5, abs=1e-9)  # nearest allowed: s itself
    far = find(core.sample(0.5).pos, 3.4)  # nearest on the window is its far end
    assert far == pytest.approx(3.4 - core.near_window_s, abs=1e-9)


def test_line_hold_and_stream_keep_the_reference_phase():
    """Cores whose directions do not depend on the phase return s unchanged."""
    line = _cores()["line"]
    assert line.direction_phase([9.0, 9.0, 9.0], 1.2) == 1.2
    assert HoldCore([0, 0, 0], np.eye(3)).direction_phase([1.0, 0, 0], 0.5) == 0.5
