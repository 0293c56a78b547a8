"""Reference step: phase conditioning by ρ, bounded lead, nominal phase, replace, motion state."""

from __future__ import annotations

import math

import msgspec
import numpy as np
import pytest

from kpid.kernel.motion import CircleCore, HoldCore, LineCore, StreamCore, WaypointsCore
from kpid.kernel.reference import MotionParams, ReferenceGenerator, pose_minus
from kpid.kernel.so3 import rot_x, rot_z, rotation_error

DT = 0.002
R_A = rot_z(0.4) @ rot_x(-0.3)


def _line(duration=2.0):
    return LineCore([0.3, 0.2, 0.1], R_A, [0.5, 0.1, 0.2], rot_z(0.5) @ R_A, duration)


def _run_following(gen, core, rho, n, t0=0.0):
    """Step n times with the palm exactly on the conditioned reference (no lead)."""
    gen.start(core, t0)
    palm = np.array(core.sample(0.0).pos)
    out = None
    for k in range(1, n + 1):
        out = gen.step(t0 + k * DT, rho, palm)
        palm = out.target.pos
    return out


def test_rho_half_advances_phase_at_half_rate_and_nominal_is_unaffected():
    """ρ = 0.5: s grows at 0.5 s/s while s_nom = t − t_start; ρ = 1: s = s_nom."""
    gen = ReferenceGenerator()
    out = _run_following(gen, _line(), 0.5, 500, t0=3.0)
    assert out.s == pytest.approx(0.5, abs=1e-9)
    assert out.s_nom == pytest.approx(1.0, abs=1e-9)
    assert out.rate == pytest.approx(0.5)
    assert np.allclose(out.nominal_pos, _line().sample(1.0).pos)
    out1 = _run_following(ReferenceGenerator(), _line(), 1.0, 500)
    assert out1.s == pytest.approx(out1.s_nom)


def test_rho_is_clipped_to_rho_min_and_one():
    """ρ outside [rho_min, 1] is clipped: ρ = 3 advances at 1, ρ = 0 at rho_min."""
    gen = ReferenceGenerator(MotionParams(rho_min=0.2))
    assert _run_following(gen, _line(), 3.0, 100).s == pytest.approx(0.2)
    assert _run_following(gen, _line(), 0.0, 100).s == pytest.approx(0.04)


def test_twist_is_phase_derivative_times_rate():
    """Target twist = [dpos_ds, omega_ds] · ρ and matches differences of consecutive targets."""
    gen = ReferenceGenerator()
    gen.start(_line(), 0.0)
    palm = _line().sample(0.0).pos
    prev = None
    for k in range(1, 300):
        out = gen.step(k * DT, 0.7, palm)
        palm = out.target.pos
        if prev is not None and k > 5:
            fd_v = (out.target.pos - prev.target.pos) / DT
            fd_w = rotation_error(out.target.rot, prev.target.rot) / DT
            mid = 0.5 * (out.target.twist + prev.target.twist)
            assert np.allclose(mid[:3], fd_v, atol=2e-4)
            assert np.allclose(mid[3:], fd_w, atol=2e-4)
        prev = out
    smp = _line().sample(out.s)
    assert np.allclose(out.target.twist, np.r_[smp.dpos_ds, smp.omega_ds] * 0.7)


def test_phase_stops_when_hand_is_held_and_lead_stays_bounded():
    """Palm held at the start: the phase advances until the reference leads by lead_max, then
    stops; the lead never exceeds lead_max + one step's advance; the nominal phase runs on."""
    params = MotionParams(lead_max_m=0.05)
    gen = ReferenceGenerator(params)
    core = LineCore([0, 0, 0], np.eye(3), [0.5, 0, 0], None, 2.0)
    gen.start(core, 0.0)
    palm = np.zeros(3)
    vmax = 1.875 * 0.5 / 2.0
    leads, ss = [], []
    for k in range(1, 1500):
        out = gen.step(k * DT, 1.0, palm)
        leads.append(float(np.linalg.norm(out.target.pos - palm)))
        ss.append(out.s)
    assert max(leads) <= 0.05 + vmax * DT + 1e-12
    assert max(leads) > 0.045  # it did get close to the bound
    assert ss[-1] - ss[-500] < 1e-6  # the phase stopped
    assert out.s_nom == pytest.approx(2.0)  # nominal ran to the end
    assert not out.done and out.gate < 1e-3
    # releasing the hand (palm follows) lets the phase run again
    for k in range(1500, 1600):
        out = gen.step(k * DT, 1.0, out.target.pos)
    assert out.s > ss[-1] + 0.15


def test_gate_goes_smoothly_from_one_to_zero():
    """gate(lead) = 1 up to (1 − f)·lead_max, 0 at lead_max, monotone and continuous between."""
    gen = ReferenceGenerator(MotionParams(lead_max_m=0.04, lead_soft_fraction=0.5))
    assert gen.gate(0.0) == 1.0 and gen.gate(0.02) == 1.0
    assert gen.gate(0.04) == 0.0 and gen.gate(1.0) == 0.0
    g = [gen.gate(x) for x in np.linspace(0.02, 0.04, 201)]
    assert np.all(np.diff(g) <= 0.0) and max(abs(np.diff(g))) < 0.02
    hard = ReferenceGenerator(MotionParams(lead_max_m=0.05, lead_soft_fraction=0.0))
    assert hard.gate(0.0499) == 1.0 and hard.gate(0.05) == 0.0


def test_along_tangent_lead_ignores_sideways_offsets():
    """lead_measure="along_tangent": a palm held 10 cm beside the path does not stall the phase,
    while with "distance" it does."""
    core = LineCore([0, 0, 0], np.eye(3), [0.5, 0, 0], None, 2.0)
    outs = {}
    for measure in ("distance", "along_tangent"):
        gen = ReferenceGenerator(MotionParams(lead_measure=measure))
        gen.start(core, 0.0)
        for k in range(1, 400):
            tgt = gen.output.target.pos if gen.output else np.zeros(3)
            out = gen.step(k * DT, 1.0, tgt + np.array([0.0, 0.1, 0.0]))
        outs[measure] = out.s
    assert outs["distance"] < 1e-9
    assert outs["along_tangent"] == pytest.approx(399 * DT)


def test_done_and_progress():
    """progress = s / s_end; done once s reaches s_end; the end pose is held afterwards."""
    gen = ReferenceGenerator()
    out = _run_following(gen, _line(1.0), 1.0, 250)
    assert out.progress == pytest.approx(0.5) and not out.done
    out = _run_following(gen, _line(1.0), 1.0, 600)
    assert out.done and out.progress == 1.0 and out.s == 1.0 and out.rate == 0.0
    assert np.allclose(out.target.pos, [0.5, 0.1, 0.2]) and not out.target.twist.any()
    hold = _run_following(ReferenceGenerator(), HoldCore([0, 0, 0], np.eye(3)), 1.0, 10)
    assert hold.progress == 0.0 and not hold.done


def test_replace_does_not_jump_the_target():
    """replace() mid-motion with a core starting elsewhere: consecutive targets stay close (no
    jump), the offset is blended out over ramp_s, then the new core is tracked exactly."""
    params = MotionParams(ramp_s=0.5)
    gen = ReferenceGenerator(params)
    gen.start(_line(), 0.0)
    palm = _line().sample(0.0).pos
    for k in range(1, 250):
        out = gen.step(k * DT, 1.0, palm)
        palm = out.target.pos
    before = out.target
    new = HoldCore([0.35, 0.25, 0.12], np.eye(3))  # 2-4 cm and ~40 deg away
    t_rep = 249 * DT
    gen.replace(new, t_rep)
    pos, rot = gen.pose()
    assert np.allclose(pos, before.pos) and np.allclose(rot, before.rot)
    prev = before
    max_dp, max_dw = 0.0, 0.0
    for k in range(250, 250 + 400):
        out = gen.step(k * DT, 1.0, palm)
        max_dp = max(max_dp, float(np.linalg.norm(out.target.pos - prev.pos)))
        max_dw = max(max_dw, float(np.linalg.norm(rotation_error(out.target.rot, prev.rot))))
        prev = out.target
        palm = out.target.pos
    assert max_dp < 1e-3 and max_dw < 0.01  # a jump would be several cm / tens of degrees
    assert np.allclose(out.target.pos, new.pos) and np.allclose(out.target.rot, new.rot)
    assert not out.target.twist.any()


def test_replace_with_core_built_from_pose_needs_no_blend():
    """A new core started at gen.pose() continues exactly from the current reference."""
    gen = ReferenceGenerator()
    out = _run_following(gen, _line(), 1.0, 200)
    pos, rot = gen.pose()
    gen.replace(LineCore(pos, rot, pos + [0, 0, 0.1], None, 1.0), 200 * DT)
    assert gen._blend is None
    out2 = gen.step(201 * DT, 1.0, pos)
    assert np.linalg.norm(out2.target.pos - out.target.pos) < 1e-5


def test_hand_motion_state_matches_definitions():
    """HandMotionState: e_cond = r_t ⊖ x, e_nom_h = x*(s_nom + h) ⊖ x, e_cond_h = r(s + ρh) ⊖ x,
    dr_drho_h matches a central difference in ρ of r(s + ρh), tangent = core.tangent(s_dir) at
    the hand's own (lagging) place on the path."""
    core = CircleCore([0.3, 0.2, 0.0], [0.2, 0, 1], [0.45, 0.2, 0.05], R_A, total_angle_rad=4.0,
                      rate_rad_s=1.5, keep_orientation=False)
    gen = ReferenceGenerator()
    gen.start(core, 0.0)
    palm = core.sample(0.0).pos
    for k in range(1, 400):
        out = gen.step(k * DT, 0.6, palm)
        palm = out.target.pos - np.array([0.003, 0.0, 0.002])  # lag a little
    x_pos = palm + np.array([0.001, -0.002, 0.0])
    x_rot = rot_x(0.05) @ out.target.rot
    rho, h = 0.6, 0.01
    hms = gen.hand_motion_state(x_pos, x_rot, np.arange(6.0), -np.arange(6.0), rho, h)
    assert np.allclose(hms.e_cond, pose_minus(out.target.pos, out.target.rot, x_pos, x_rot))
    nom = core.sample(out.s_nom + h)
    assert np.allclose(hms.e_nom_h, pose_minus(nom.pos, nom.rot, x_pos, x_rot))
    cond = core.sample(out.s + rho * h)
    assert np.allclose(hms.e_cond_h, pose_minus(cond.pos, cond.rot, x_pos, x_rot))
    d = 1e-4
    a, b = core.sample(out.s + (rho - d) * h), core.sample(out.s + (rho + d) * h)
    fd = np.r_[(b.pos - a.pos) / (2 * d), rotation_error(b.rot, a.rot) / (2 * d)]
    assert np.allclose(hms.dr_drho_h, fd, atol=1e-8)
    assert np.linalg.norm(hms.dr_drho_h[:3]) > 1e-3  # non-trivial
    assert gen.s_dir < out.s - 1e-3  # the hand lags its reference
    assert np.allclose(hms.tangent, core.tangent(gen.s_dir))
    assert np.allclose(hms.twist, np.arange(6.0)) and np.allclose(hms.wrench_est, -np.arange(6.0))


def test_hand_motion_state_at_the_end_has_no_rho_authority():
    """Once s + ρh reaches s_end, ∂r/∂ρ = 0 (the phase cannot advance past the end)."""
    gen = ReferenceGenerator()
    _run_following(gen, _line(0.5), 1.0, 400)
    hms = gen.hand_motion_state(np.zeros(3), np.eye(3), np.zeros(6), np.zeros(6), 1.0)
    assert not hms.dr_drho_h.any()


def test_stream_core_through_generator_is_wall_clock_and_reports_stale():
    """Stream: phase = t − t0 regardless of ρ and lead; stale after the staleness time."""
    core = StreamCore(0.2, [0, 0, 0], np.eye(3), t0=5.0)
    gen = ReferenceGenerator()
    gen.start(core, 5.0)
    core.push(5.02, [0.01, 0, 0])
    core.push(5.04, [0.02, 0, 0])
    out = gen.step(5.05, 0.0, np.array([1.0, 1.0, 1.0]))
    assert out.s == pytest.approx(0.05) and out.s_nom == pytest.approx(0.05)
    assert np.allclose(out.target.pos, [0.015, 0, 0])  # one interval behind the stream
    assert np.allclose(out.target.twist[:3], [0.5, 0, 0])
    assert not out.stale
    out = gen.step(5.3, 1.0, np.zeros(3))
    assert out.stale and np.allclose(out.target.pos, [0.02, 0, 0]) and not out.target.twist.any()
    hms = gen.hand_motion_state(np.zeros(3), np.eye(3), np.zeros(6), np.zeros(6), 1.0)
    assert not hms.dr_drho_h.any()


def test_waypoints_core_through_generator_reaches_the_end():
    """The generator runs any core to its end pose (waypoints here)."""
    core = WaypointsCore([0, 0, 0], np.eye(3), [([0.1, 0, 0], None, 0.5), ([0.1, 0.1, 0], rot_z(0.3), 1.0)])
    out = _run_following(ReferenceGenerator(), core, 1.0, 600)
    assert out.done and np.allclose(out.target.pos, [0.1, 0.1, 0]) and np.allclose(out.target.rot, rot_z(0.3))


def test_step_before_start_raises_and_time_going_back_does_not_advance():
    """No core: step raises a KpidError; a time earlier than the last step counts as dt = 0."""
    from kpid.errors import KpidError

    gen = ReferenceGenerator()
    with pytest.raises(KpidError):
        gen.step(0.0, 1.0, np.zeros(3))
    _run_following(gen, _line(), 1.0, 100)
    s = gen.s
    gen.step(0.1, 1.0, gen.pose()[0])
    assert gen.s == s


@pytest.mark.parametrize(
    "field,value",
    [("lead_max_m", 0.0), ("lead_max_m", math.inf), ("rho_min", 1.5), ("rho_min", -0.1),
     ("stream_staleness_s", 0.0), ("ramp_s", -1.0), ("lead_soft_fraction", 2.0), ("lead_measure", "x"),
     ("lead_max_m", "5")],
)
def test_motion_params_reject_bad_values_naming_the_field(field, value):
    """MotionParams(...) raises ValueError("<field>: <reason>, got <value>")."""
    with pytest.raises(ValueError, match=f"^{field}: .*, got "):
        MotionParams(**{field: value})


def test_motion_params_decode_from_toml_and_reject_unknown_fields():
    """The struct decodes from TOML (as a config section would) and forbids unknown keys."""
    p = msgspec.toml.decode(b"lead_max_m = 0.03\nramp_s = 0.25\n", type=MotionParams)
    assert p.lead_max_m == 0.03 and p.ramp_s == 0.25 and p.rho_min == 0.0
    with pytest.raises(msgspec.ValidationError):
        msgspec.toml.decode(b"lead_max = 0.03\n", type=MotionParams)
    with pytest.raises(msgspec.ValidationError):
        msgspec.toml.decode(b"lead_max_m = -1.0\n", type=MotionParams)


def test_lead_is_measured_along_the_tangent_at_the_hand():
    """On a circle, a hand 25° behind its reference: the lead is (r − x)·t at the hand's own angle,
    the chord's component along the hand's own direction of travel, and the tangent the
    generator reports (for the contract's directions) is that one too."""
    core = CircleCore([0.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -0.12], np.eye(3),
                      total_angle_rad=2 * np.pi, rate_rad_s=1.0)
    gen = ReferenceGenerator(MotionParams(lead_max_m=0.5))
    gen.start(core, 0.0)
    s_ref = 3.0
    for k in range(1, int(s_ref / DT) + 1):
        gen.step(k * DT, 1.0, core.sample(k * DT).pos)  # hand on the reference: the gate stays open
    out = gen.output
    psi_ref = core.angle_at(out.s)[0]
    hand = core.sample(core.phase_of_angle(psi_ref - np.radians(25.0))).pos
    out2 = gen.step((int(s_ref / DT) + 1) * DT, 1.0, hand)
    t_hand = core.tangent(core.phase_of_angle(psi_ref - np.radians(25.0)))
    assert abs(gen.s_dir - core.phase_of_angle(psi_ref - np.radians(25.0))) < 1e-6
    assert np.isclose(out2.lead_m, (out.target.pos - hand) @ t_hand, atol=1e-9)
    assert abs(t_hand @ core.tangent(out.s)) < np.cos(np.radians(20.0))  # a different direction
    assert np.allclose(gen.tangent(), t_hand)
