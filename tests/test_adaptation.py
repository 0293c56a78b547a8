"""Adaptation step (paper eq. adaptation, Supp. S1): closed form, QP, bands, tracking, feedforward, robustness."""

from __future__ import annotations

import math

import numpy as np
import pytest

from kpid.kernel.adaptation import AdaptationParams, AdaptationStep
from kpid.errors import SolverError
from kpid.kernel.adaptation import qp as qp_module
from kpid.kernel.types import HANDS, HandMotionState, ResolvedSpec, SpecDef

try:
    from kpid.kernel.impedance import ImpedanceParams
except ImportError:  # pragma: no cover - fallback while the impedance module is being written
    from dataclasses import dataclass

    @dataclass(frozen=True)
    class ImpedanceParams:  # type: ignore[no-redef]
        kp_trans_n_m: float = 300.0
        kp_trans_bounds_n_m: tuple = (30.0, 1000.0)
        kp_soft_trans_n_m: float = 100.0
        kp_rot_nm_rad: float = 10.0
        kp_rot_bounds_nm_rad: tuple = (1.0, 40.0)
        kp_soft_rot_nm_rad: float = 3.0
        damping_ratio: float = 1.0
        apparent_mass_kg: float = 1.0
        apparent_inertia_kg_m2: float = 0.01


IMP = ImpedanceParams()
TRANS, ROT = slice(0, 3), slice(3, 6)


# ---------------------------------------------------------------------------- helpers
def spec(index, hand="left", space="translational", req="constrained", f_min=None, f_max=None, channels=("gain",)):
    return SpecDef(index, hand, space, req, f_min, f_max, frozenset(channels), direction=None, name=f"s{index}")


def col(*v):
    v = np.asarray(v, dtype=float)
    return (v / np.linalg.norm(v)).reshape(3, 1)


def plane(n):
    """(3,2) orthonormal basis of the plane normal to n."""
    n = np.asarray(n, float) / np.linalg.norm(n)
    a = np.eye(3)[np.argmin(np.abs(n))]
    b1 = a - n * (n @ a)
    b1 /= np.linalg.norm(b1)
    return np.stack([b1, np.cross(n, b1)], axis=1)


def six(lin=(0, 0, 0), ang=(0, 0, 0)):
    return np.concatenate([np.asarray(lin, float), np.asarray(ang, float)])


def motion(e_cond=None, e_nom_h=None, e_cond_h=None, dr=None, twist=None, wrench=None):
    z = np.zeros(6)
    return HandMotionState(
        e_cond=z.copy() if e_cond is None else np.asarray(e_cond, float),
        e_nom_h=z.copy() if e_nom_h is None else np.asarray(e_nom_h, float),
        e_cond_h=z.copy() if e_cond_h is None else np.asarray(e_cond_h, float),
        dr_drho_h=z.copy() if dr is None else np.asarray(dr, float),
        twist=z.copy() if twist is None else np.asarray(twist, float),
        wrench_est=z.copy() if wrench is None else np.asarray(wrench, float),
    )


def make(specs, imp=IMP, **kw):
    ad = AdaptationStep(imp, AdaptationParams(**kw))
    ad.start(specs)
    return ad


def lift(space, B):
    L = np.zeros((6, B.shape[1]))
    L[TRANS if space == "translational" else ROT] = B
    return L


def impedance_force(theta, e, v):
    return theta.stiffness @ e - theta.damping @ v + theta.feedforward


# ---------------------------------------------------------------------------- closed form vs QP
def _random_single_case(rng, active_bounds):
    space = "translational" if rng.random() < 0.6 else "rotational"
    rot = space == "rotational"
    B = col(*rng.normal(size=3))
    sl = ROT if rot else TRANS
    e = np.zeros(6)
    v = np.zeros(6)
    w = np.zeros(6)
    e[sl] = rng.normal(scale=0.3 if rot else 0.03, size=3)
    v[sl] = rng.normal(scale=0.2 if rot else 0.05, size=3)
    w[sl] = rng.normal(scale=2.0 if rot else 20.0, size=3)
    fh = float(B[:, 0] @ w[sl])
    kind = rng.integers(3)
    width = abs(rng.normal(scale=1.0 if rot else 10.0))
    centre = fh + rng.normal(scale=1.5 if rot else 15.0)
    f_min, f_max = [(centre - width, None), (None, centre + width), (centre - width, centre + width)][kind]
    kd = rng.uniform(*(IMP.kp_rot_bounds_nm_rad if rot else IMP.kp_trans_bounds_n_m))
    imp = ImpedanceParams(**{("kp_rot_nm_rad" if rot else "kp_trans_n_m"): float(kd)})
    if active_bounds:  # small trust region: the clip is active in most cases
        kw = dict(dk_max_per_step_trans_n_m=20.0, dk_max_per_step_rot_nm_rad=0.5)
    else:  # trust region covering the whole stiffness range: only the stiffness bounds clip
        kw = dict(dk_max_per_step_trans_n_m=2000.0, dk_max_per_step_rot_nm_rad=100.0)
    s = spec(0, space=space, f_min=f_min, f_max=f_max)
    return s, B, motion(e_cond=e, twist=v, wrench=w), imp, kw


@pytest.mark.parametrize("active_bounds", [False, True])
def test_closed_form_equals_qp_on_single_direction_cases(active_bounds):
    """eq. (gain) and the bounded QP give the same stiffness and predicted force for one constrained gain-only direction."""
    rng = np.random.default_rng(7 + int(active_bounds))
    clipped = interior = 0
    for _ in range(40):
        s, B, m, imp, kw = _random_single_case(rng, active_bounds)
        cf = make([s], imp, use_closed_form=True, **kw)
        qp = make([s], imp, use_closed_form=False, **kw)
        k0 = cf.stiffness(0)
        o1 = cf.step([ResolvedSpec(s, B)], {"left": m})
        o2 = qp.step([ResolvedSpec(s, B)], {"left": m})
        assert o1.status == "closed_form" and o1.used_closed_form
        assert o2.status == "optimal" and not o2.used_closed_form
        k1, k2 = o1.specs[0].stiffness, o2.specs[0].stiffness
        assert k1 == pytest.approx(k2, abs=1e-4, rel=1e-6)
        assert o1.specs[0].force_predicted == pytest.approx(o2.specs[0].force_predicted, abs=1e-5)
        assert o1.specs[0].unattainable == o2.specs[0].unattainable
        dk = kw["dk_max_per_step_rot_nm_rad" if s.space == "rotational" else "dk_max_per_step_trans_n_m"]
        lo, hi = imp.kp_rot_bounds_nm_rad if s.space == "rotational" else imp.kp_trans_bounds_n_m
        if min(abs(k1 - max(lo, k0 - dk)), abs(k1 - min(hi, k0 + dk))) < 1e-9 and k1 != k0:
            clipped += 1
        elif k1 != k0:
            interior += 1
    # the cases exercise both an active clip and an interior solution
    assert clipped >= (5 if active_bounds else 1) and interior >= (1 if active_bounds else 5)


def test_constrained_spec_keeps_stiffness_while_force_in_band():
    """A constrained spec with the measured force inside its band keeps its stiffness (both paths)."""
    s = spec(0, f_min=-5.0, f_max=10.0)
    B = col(0, 0, 1)
    m = motion(e_cond=six((0, 0, 0.02)), twist=six((0, 0, 0.01)), wrench=six((1, 2, 6.0)))
    for cf in (True, False):
        ad = make([s], use_closed_form=cf)
        for _ in range(5):
            out = ad.step([ResolvedSpec(s, B)], {"left": m})
        assert out.specs[0].stiffness == pytest.approx(IMP.kp_trans_n_m, abs=1e-9)
        assert out.specs[0].band_held
        assert out.specs[0].force_predicted == pytest.approx(6.0, abs=1e-9)


@pytest.mark.parametrize("use_closed_form", [True, False])
def test_constrained_spec_reaches_violated_boundary_when_attainable(use_closed_form):
    """Force above f_max: one step lowers k so that the predicted force equals f_max (within bounds and trust region)."""
    s = spec(0, f_max=10.0)
    B = col(0, 0, 1)
    e, v = 0.05, 0.02
    m = motion(e_cond=six((0, 0, e)), twist=six((0, 0, v)), wrench=six((0, 0, 13.0)))
    ad = make([s], use_closed_form=use_closed_form)
    out = ad.step([ResolvedSpec(s, B)], {"left": m})
    sp = out.specs[0]
    assert not sp.band_held and not sp.unattainable
    assert sp.force_predicted == pytest.approx(10.0, abs=1e-5)
    beta = 1.0 * math.sqrt(IMP.apparent_mass_kg / 300.0)
    a = e - v * beta
    assert sp.stiffness == pytest.approx(300.0 + (10.0 - 13.0) / a, abs=1e-3)
    # and a force below f_min raises k to reach f_min
    s2 = spec(0, f_min=8.0)
    ad2 = make([s2], use_closed_form=use_closed_form)
    out2 = ad2.step([ResolvedSpec(s2, B)], {"left": motion(e_cond=six((0, 0, e)), twist=six((0, 0, v)), wrench=six((0, 0, 3.0)))})
    assert out2.specs[0].force_predicted == pytest.approx(8.0, abs=1e-5)
    assert out2.specs[0].stiffness > 300.0


@pytest.mark.parametrize("use_closed_form", [True, False])
def test_unattainable_band_gives_least_violation_endpoint_and_flag(use_closed_form):
    """A band out of reach: k goes to the bound of least predicted violation and the spec is flagged."""
    s = spec(0, f_max=10.0)
    B = col(1, 0, 0)
    e, fh = 0.02, 40.0  # needs Δk = -1500: beyond the lower stiffness bound
    m = motion(e_cond=six((e, 0, 0)), wrench=six((fh, 0, 0)))
    ad = make([s], use_closed_form=use_closed_form, dk_max_per_step_trans_n_m=5000.0)
    out = ad.step([ResolvedSpec(s, B)], {"left": m})
    sp = out.specs[0]
    lo, hi = IMP.kp_trans_bounds_n_m
    assert sp.stiffness == pytest.approx(lo, abs=1e-4)
    assert sp.unattainable
    assert sp.force_predicted == pytest.approx(fh + e * (lo - 300.0), abs=1e-4)
    # least violation over the whole admissible range
    ks = np.linspace(lo, hi, 500)
    viol = np.maximum(fh + e * (ks - 300.0) - 10.0, 0.0)
    assert sp.force_predicted - 10.0 <= viol.min() + 1e-6
    # with the default trust region the endpoint is the trust-region bound, still flagged
    ad2 = make([s], use_closed_form=use_closed_form)
    sp2 = ad2.step([ResolvedSpec(s, B)], {"left": m}).specs[0]
    assert sp2.stiffness == pytest.approx(300.0 - ad2.params.dk_max_per_step_trans_n_m, abs=1e-4)
    assert sp2.unattainable


def test_zero_gain_authority_keeps_stiffness():
    """With e − vβ = 0 the gain has no local force authority: k is kept by both paths."""
    s = spec(0, f_max=1.0)
    B = col(0, 1, 0)
    m = motion(wrench=six((0, 20.0, 0)))  # e = v = 0
    for cf in (True, False):
        out = make([s], use_closed_form=cf).step([ResolvedSpec(s, B)], {"left": m})
        assert out.specs[0].stiffness == 300.0
        assert out.specs[0].unattainable


# ---------------------------------------------------------------------------- objectives
@pytest.mark.parametrize("space,soft,default", [("translational", 100.0, 300.0), ("rotational", 3.0, 10.0)])
def test_compliant_spec_moves_stiffness_toward_soft_target(space, soft, default):
    """A compliant gain spec lowers its stiffness monotonically to the soft target (100 N/m, 3 N·m/rad)."""
    s = spec(0, space=space, req="compliant")
    B = col(0.3, -0.2, 1.0)
    ad = make([s])
    ks = []
    for _ in range(40):
        ks.append(ad.step([ResolvedSpec(s, B)], {"left": motion()}).specs[0].stiffness)
    assert ks[0] < default
    assert all(b <= a + 1e-12 for a, b in zip(ks, ks[1:]))
    assert ks[-1] == pytest.approx(soft, abs=0.01 * soft)
    assert ks[-1] >= soft - 1e-6


def _winch_case(rho_min=0.0):
    t = np.array([0.0, 1.0, 0.0])  # tangent of the handle's circle at the hand
    specs = [
        spec(0, req="tracking", channels=("gain", "reference")),
        spec(1, req="compliant", channels=("gain",)),
    ]
    bases = [t.reshape(3, 1), plane(t)]
    lag = 0.02  # hand 2 cm behind the conditioned reference along the tangent
    m = motion(
        e_cond=six(lag * t),
        e_nom_h=six((lag + 0.0005) * t),
        e_cond_h=six((lag + 0.0005) * t),
        dr=six(0.0005 * t),  # 5 cm/s nominal speed over h = 10 ms
        twist=six(0.005 * t),  # slow: the handle resists
        wrench=six(300.0 * lag * t),
    )
    return specs, bases, m


def test_lagging_tracking_spec_raises_tangential_stiffness_and_lowers_rho():
    """The winch behaviour: hand behind the reference along the tangent ⇒ k_tangent up and ρ down."""
    specs, bases, m = _winch_case()
    ad = make(specs)
    res = [ResolvedSpec(s, B) for s, B in zip(specs, bases)]
    out = ad.step(res, {"left": m})
    assert out.status == "optimal"
    assert out.specs[0].stiffness > 300.0
    assert out.rho["left"] < 1.0
    assert out.rho["right"] == 1.0
    k_prev, rho_prev = out.specs[0].stiffness, out.rho["left"]
    for _ in range(5):
        out = ad.step(res, {"left": m})
        assert out.specs[0].stiffness >= k_prev and out.rho["left"] <= rho_prev
        k_prev, rho_prev = out.specs[0].stiffness, out.rho["left"]
    assert out.specs[0].stiffness > 600.0 and out.rho["left"] < 0.97
    # rendered θ: stiff along the tangent, soft (toward 100 N/m) across it
    K = out.theta["left"].stiffness
    t = bases[0][:, 0]
    assert t @ K[TRANS, TRANS] @ t == pytest.approx(out.specs[0].stiffness)
    n1 = bases[1][:, 0]
    assert n1 @ K[TRANS, TRANS] @ n1 == pytest.approx(out.specs[1].stiffness) and out.specs[1].stiffness < 300.0


def test_hand_ahead_of_reference_does_not_lower_rho():
    """Sign check of the tracking surrogate: with the hand ahead (negative lag) ρ is not reduced."""
    specs, bases, _ = _winch_case()
    t = bases[0][:, 0]
    m = motion(e_cond=six(-0.01 * t), e_nom_h=six(-0.0095 * t), e_cond_h=six(-0.0095 * t), dr=six(0.0005 * t))
    ad = make(specs)
    out = ad.step([ResolvedSpec(s, B) for s, B in zip(specs, bases)], {"left": m})
    assert out.rho["left"] == pytest.approx(1.0)


def test_feedforward_target_force_regulates_contact_force_writing():
    """Writing: a feedforward spec with band [5, 5] along the board normal drives a compliant contact to 5 N."""
    n = np.array([1.0, 0.0, 0.0])  # board normal (robot pushes +x)
    specs = [
        spec(0, req="constrained", f_min=5.0, f_max=5.0, channels=("feedforward",)),
        spec(1, req="tracking", channels=("gain",)),
    ]
    bases = [n.reshape(3, 1), plane(n)]
    res = [ResolvedSpec(s, B) for s, B in zip(specs, bases)]
    ad = make(specs)
    k_env, depth = 3000.0, 0.005  # board stiffness [N/m], reference 5 mm behind the surface
    forces = []
    for _ in range(15):
        th = ad.render(res)["left"]
        K = float(n @ th.stiffness[TRANS, TRANS] @ n)
        u = float(n @ th.feedforward[TRANS])
        # quasi-static equilibrium of impedance and board: K (depth - p) + u = k_env p
        p = (K * depth + u) / (K + k_env)
        f = k_env * p
        forces.append(f)
        out = ad.step(res, {"left": motion(e_cond=six((depth - p) * n), wrench=six(f * n))})
        assert out.specs[1].stiffness == 300.0  # nothing asks the tracking spec to change (no error)
    assert abs(forces[0] - 5.0) > 0.5  # starts at the band's target as feedforward, plus the spring's push
    assert abs(forces[-1] - 5.0) < 1e-3
    assert out.specs[0].stiffness == 300.0  # feedforward-only: gain untouched
    assert out.rho["left"] == 1.0


@pytest.mark.parametrize("band, target", [((3.0, 5.0), 4.0), ((2.0, None), 2.0), ((None, -1.5), -1.5), ((-2.0, None), 0.0)])
def test_constrained_feedforward_spec_starts_at_its_band_target(band, target):
    """The contract's force target is the feedforward the arm starts with (the paper's writing
    comparison); with the adaptation off (kpi_fixed) it stays there; a gain-only band starts at 0."""
    n = np.array([0.0, 1.0, 0.0])
    specs = [spec(0, req="constrained", f_min=band[0], f_max=band[1], channels=("feedforward",)),
             spec(1, hand="right", req="constrained", f_min=3.0, f_max=5.0, channels=("gain",))]
    res = [ResolvedSpec(specs[0], n.reshape(3, 1)), ResolvedSpec(specs[1], n.reshape(3, 1))]
    for enabled in (True, False):
        ad = make(specs, enabled=enabled)
        th = ad.render(res)
        assert float(n @ th["left"].feedforward[TRANS]) == pytest.approx(target)
        assert np.all(th["left"].feedforward[ROT] == 0.0)
        assert np.all(th["right"].feedforward == 0.0)
    # not adapting: the feedforward holds whatever the force does
    ad = make(specs, enabled=False)
    for f in (0.0, 10.0, -10.0):
        out = ad.step(res, {h: motion(wrench=six(f * n)) for h in HANDS})
        assert float(n @ out.theta["left"].feedforward[TRANS]) == pytest.approx(target)


@pytest.mark.parametrize("e_n", [0.0, 0.02, -0.03])
def test_feedforward_does_not_wind_up_in_free_space(e_n):
    """No contact (the force stays 0 whatever u does): u stops where the quasi-static contact force
    k e + u would reach the band's far edge plus the margin, not at u_max; with the bound off it
    winds up to u_max."""
    n = np.array([1.0, 0.0, 0.0])
    specs = [spec(0, req="constrained", f_min=3.0, f_max=5.0, channels=("feedforward",))]
    res = [ResolvedSpec(specs[0], n.reshape(3, 1))]
    k = IMP.kp_trans_n_m
    for margin, expect in ((2.0, 5.0 + 2.0 - k * e_n), (1e9, 30.0)):
        ad = make(specs, u_band_margin_n=margin)
        for _ in range(40):
            out = ad.step(res, {h: motion(e_cond=six(e_n * n)) for h in HANDS})
        u = float(n @ out.theta["left"].feedforward[TRANS])
        assert u == pytest.approx(min(max(expect, -30.0), 30.0), abs=1e-3), (margin, u)


def test_feedforward_start_is_clipped_to_its_bound():
    n = np.array([1.0, 0.0, 0.0])
    specs = [spec(0, req="constrained", f_min=80.0, f_max=100.0, channels=("feedforward",))]
    ad = make(specs, u_max_n=30.0)
    th = ad.render([ResolvedSpec(specs[0], n.reshape(3, 1))])
    assert float(n @ th["left"].feedforward[TRANS]) == pytest.approx(30.0)


def test_two_palms_with_separate_bands_solve_in_one_qp(monkeypatch):
    """Bimanual: both palms' bands are met by one QP call (paper: both arms in the same problem)."""
    calls = []
    real = qp_module._solve_daqp

    def counting(layout):
        calls.append("daqp")
        return real(layout)

    monkeypatch.setattr(qp_module, "_solve_daqp", counting)
    specs = [spec(0, hand="left", f_max=10.0), spec(1, hand="right", f_min=5.0, f_max=20.0)]
    bases = [col(0, 0, 1), col(0, -1, 0)]
    mot = {
        "left": motion(e_cond=six((0, 0, 0.05)), wrench=six((0, 0, 15.0))),
        "right": motion(e_cond=six((0, -0.04, 0)), wrench=six((0, -2.0, 0))),
    }
    ad = make(specs)
    out = ad.step([ResolvedSpec(s, B) for s, B in zip(specs, bases)], mot)
    assert len(calls) == 1 and out.status == "optimal"
    assert out.specs[0].force_predicted == pytest.approx(10.0, abs=1e-5)
    assert out.specs[1].force_predicted == pytest.approx(5.0, abs=1e-5)
    assert out.specs[0].stiffness == pytest.approx(200.0, abs=1e-3)
    assert out.specs[1].stiffness == pytest.approx(375.0, abs=1e-3)
    # each hand's θ carries its own spec
    z = np.array([0, 0, 1.0])
    y = np.array([0, 1.0, 0])
    assert z @ out.theta["left"].stiffness[TRANS, TRANS] @ z == pytest.approx(200.0, abs=1e-3)
    assert y @ out.theta["right"].stiffness[TRANS, TRANS] @ y == pytest.approx(375.0, abs=1e-3)


def test_subspace_norm_bound_polygon_and_lower_bound():
    """A 2-D band bounds the norm: exact along the measured force, within the circumscribed octagon elsewhere."""
    nrm = np.array([0.0, 0.0, 1.0])
    B = plane(nrm)
    s = spec(0, f_max=8.0, channels=("feedforward",))
    w = six(B @ np.array([9.0, 6.0]))  # norm 10.8 > 8
    ad = make([s], du_max_per_step_n=50.0)
    sp = ad.step([ResolvedSpec(s, B)], {"left": motion(wrench=w)}).specs[0]
    assert sp.force_measured == pytest.approx(math.hypot(9, 6))
    assert sp.force_predicted == pytest.approx(8.0, abs=1e-4)
    assert not sp.unattainable
    # lower bound on a norm, linearised along the measured force direction
    s2 = spec(0, f_min=12.0, channels=("feedforward",))
    ad2 = make([s2], du_max_per_step_n=50.0)
    sp2 = ad2.step([ResolvedSpec(s2, B)], {"left": motion(wrench=w)}).specs[0]
    assert sp2.force_predicted == pytest.approx(12.0, abs=1e-4)
    # direction kept: predicted vector parallel to the measured one
    a, b = sp2.force_predicted_vec, sp2.force_measured_vec
    assert abs(a[0] * b[1] - a[1] * b[0]) < 1e-6
    # gain on a subspace acts along the error's direction (here oblique to the measured force):
    # the predicted force satisfies every facet of the octagon oriented on the measured force
    s3 = spec(0, f_max=8.0, channels=("gain",))
    ad3 = make([s3], dk_max_per_step_trans_n_m=1000.0)
    e = six(B @ np.array([0.02, 0.03]))
    sp3 = ad3.step([ResolvedSpec(s3, B)], {"left": motion(e_cond=e, wrench=w)}).specs[0]
    assert sp3.stiffness < 300.0 and not sp3.unattainable
    c = np.array([9.0, 6.0]) / math.hypot(9, 6)
    for a in 2 * np.pi * np.arange(8) / 8:
        nj = np.array([c[0] * math.cos(a) - c[1] * math.sin(a), c[0] * math.sin(a) + c[1] * math.cos(a)])
        assert nj @ sp3.force_predicted_vec <= 8.0 + 1e-5
    assert 8.0 - 1e-4 <= sp3.force_predicted <= 8.0 / math.cos(math.pi / 8) + 1e-6


# ---------------------------------------------------------------------------- prediction = derivative of the law
def _fd_case(kind):
    t = np.array([0.6, 0.8, 0.0])
    if kind == "disjoint":
        specs = [
            spec(0, "left", "translational", "tracking", channels=("gain", "reference", "feedforward")),
            spec(1, "left", "translational", "constrained", f_min=-1.0, f_max=1.0, channels=("gain", "feedforward")),
            spec(2, "left", "rotational", "constrained", f_min=-0.01, f_max=0.01, channels=("gain", "feedforward")),
            spec(3, "right", "translational", "constrained", f_max=0.5, channels=("gain", "feedforward", "reference")),
            spec(4, "right", "rotational", "compliant", channels=("gain",)),
        ]
        bases = [t.reshape(3, 1), plane(t), col(0.2, -0.5, 1.0), plane((0.1, 1.0, 0.3)), plane((1.0, 0, 0))]
    else:  # overlapping subspaces: the rendered bases are Gram–Schmidt'ed (the general path)
        specs = [
            spec(0, "left", "translational", "tracking", channels=("gain", "reference", "feedforward")),
            spec(1, "left", "translational", "constrained", f_min=-1.0, f_max=1.0, channels=("gain", "feedforward")),
            spec(2, "right", "translational", "constrained", f_max=0.5, channels=("gain", "feedforward", "reference")),
            spec(3, "right", "translational", "tracking", channels=("gain",)),
            spec(4, "right", "rotational", "compliant", channels=("gain",)),
        ]
        bases = [t.reshape(3, 1), plane((0, 0, 1)), plane((0.1, 1.0, 0.3)), col(0.3, 0.5, 1.0), col(1, 0, 0)]
    return specs, bases


@pytest.mark.parametrize("kind", ["disjoint", "overlapping"])
def test_force_prediction_matches_finite_differences_of_impedance_law(kind):
    """f̂ + δW (eq. S1) equals f̂ + the change of K e − D v + F_ff between the rendered θ before and after a small step."""
    rng = np.random.default_rng(3)
    specs, bases = _fd_case(kind)
    res = [ResolvedSpec(s, B) for s, B in zip(specs, bases)]
    tiny = dict(dk_max_per_step_trans_n_m=0.5, dk_max_per_step_rot_nm_rad=0.02, drho_max_per_step=1e-3,
                du_max_per_step_n=0.01, du_max_per_step_nm=0.001)
    for trial in range(4):
        ad = make(specs, **tiny)
        mot = {}
        for h in HANDS:
            mot[h] = motion(
                e_cond=rng.normal(scale=0.03, size=6), e_nom_h=rng.normal(scale=0.03, size=6),
                e_cond_h=rng.normal(scale=0.03, size=6), dr=rng.normal(scale=0.01, size=6),
                twist=rng.normal(scale=0.1, size=6), wrench=rng.normal(scale=10.0, size=6),
            )
        for _ in range(trial):  # start from non-default parameters
            ad.step(res, mot)
        before = ad.render(res)
        rho0 = {h: ad.rho(h) for h in HANDS}
        out = ad.step(res, mot)
        moved = math.inf
        for i, (s, B) in enumerate(zip(specs, bases)):
            m = mot[s.hand]
            drho = out.rho[s.hand] - rho0[s.hand]
            F0 = impedance_force(before[s.hand], m.e_cond, m.twist)
            F1 = impedance_force(out.theta[s.hand], m.e_cond + m.dr_drho_h * drho, m.twist)
            L = lift(s.space, B)
            fd = L.T @ (m.wrench_est + F1 - F0)
            # second-order remainder only (errors here are ~1e-6 N; a missing β or K∂r/∂ρ term is ~1e-3)
            np.testing.assert_allclose(out.specs[i].force_predicted_vec, fd, rtol=0, atol=1e-5)
            moved = min(moved, float(np.abs(L.T @ (F1 - F0)).max()))
        assert moved > 1e-4  # the step did change every spec's force


@pytest.mark.parametrize("kind", ["disjoint", "overlapping"])
def test_rendered_damping_is_critical_damping_of_rendered_stiffness(kind):
    """θ.damping equals kpid.kernel.damping.critical_damping(θ.stiffness) for adapted, rotated, overlapping specs."""
    from kpid.kernel.damping import critical_damping

    specs, bases = _fd_case(kind)
    res = [ResolvedSpec(s, B) for s, B in zip(specs, bases)]
    ad = make(specs)
    rng = np.random.default_rng(5)
    for _ in range(6):
        mot = {h: motion(*(rng.normal(scale=sc, size=6) for sc in (0.03, 0.03, 0.03, 0.01, 0.1, 10.0))) for h in HANDS}
        out = ad.step(res, mot)
    assert any(abs(sp.stiffness - (300.0 if sp.space == "translational" else 10.0)) > 1.0 for sp in out.specs)
    for h in HANDS:
        th = out.theta[h]
        np.testing.assert_allclose(th.damping, critical_damping(th.stiffness, IMP), atol=1e-9)
        np.testing.assert_allclose(th.stiffness, th.stiffness.T, atol=1e-9)
    # each non-overlapped spec direction carries its own stiffness
    s0 = bases[0][:, 0]
    assert s0 @ out.theta["left"].stiffness[TRANS, TRANS] @ s0 == pytest.approx(out.specs[0].stiffness)


def test_damping_coefficients_match_damping_module():
    """The step's b(k) and β(k) are kpid.kernel.damping's critical_damping_scalar and damping_slope."""
    from kpid.kernel.damping import critical_damping_scalar, damping_slope
    from kpid.kernel.adaptation.render import Renderer

    imp = ImpedanceParams(damping_ratio=0.7, apparent_mass_kg=2.5, apparent_inertia_kg_m2=0.03)
    specs = [spec(0, space="translational", req="compliant"), spec(1, space="rotational", req="compliant")]
    ad = make(specs, imp)
    ad.step([ResolvedSpec(specs[0], col(1, 0, 0)), ResolvedSpec(specs[1], col(0, 1, 0))], {"left": motion()})
    b, beta = Renderer.spec_damping(ad._state, ad._layout)
    for i, s in enumerate(specs):
        k = ad.stiffness(i)
        assert b[i] == pytest.approx(critical_damping_scalar(k, s.space, imp), rel=1e-12)
        assert beta[i] == pytest.approx(damping_slope(k, s.space, imp), rel=1e-12)


# ---------------------------------------------------------------------------- channels and KPI-fixed
def _all_kinds_case():
    specs = [
        spec(0, "left", "translational", "constrained", f_max=2.0, channels=("gain",)),
        spec(1, "left", "rotational", "compliant", channels=("gain",)),
        spec(2, "right", "translational", "tracking", channels=("feedforward",)),
        spec(3, "right", "translational", "constrained", f_min=4.0, channels=("reference",)),
    ]
    bases = [col(0, 0, 1), col(1, 0, 0), col(0, 1, 0), col(1, 0, 0)]
    mot = {
        "left": motion(e_cond=six((0, 0, 0.05)), e_nom_h=six((0, 0, 0.05)), wrench=six((0, 0, 9.0))),
        "right": motion(e_cond=six((0.01, 0.02, 0)), e_nom_h=six((0.01, 0.03, 0)), e_cond_h=six((0.01, 0.03, 0)),
                        dr=six((-0.002, 0.001, 0)), wrench=six((1.0, 0, 0))),
    }
    return specs, bases, mot


def test_only_selected_channels_move():
    """Gain-only specs never change ρ or u; feedforward-only never changes k or ρ; reference-only never k or u."""
    specs, bases, mot = _all_kinds_case()
    res = [ResolvedSpec(s, B) for s, B in zip(specs, bases)]
    ad = make(specs)
    for _ in range(5):
        out = ad.step(res, mot)
    sp = out.specs
    assert out.rho["left"] == 1.0  # no reference channel on the left hand
    assert np.all(sp[0].feedforward == 0.0) and np.all(sp[1].feedforward == 0.0)
    assert np.all(out.theta["left"].feedforward == 0.0)
    assert sp[0].stiffness < 300.0 and sp[1].stiffness < 10.0  # the gain channels did act
    assert sp[2].stiffness == 300.0 and np.any(sp[2].feedforward != 0.0)  # feedforward-only: u moved, k not
    assert sp[3].stiffness == 300.0 and np.all(sp[3].feedforward == 0.0)
    # reference-only spec 3 raises its force along x (K ∂r/∂ρ has x-component −0.6 N per unit ρ): ρ drops
    assert out.rho["right"] < 1.0 - 0.1
    assert np.all(out.theta["right"].feedforward[[0, 2, 3, 4, 5]] == 0.0)  # u only along spec 2's y


def test_kpi_fixed_never_changes_theta():
    """enabled=False: θ stays at the contract's start values whatever the forces and errors."""
    specs, bases, mot = _all_kinds_case()
    res = [ResolvedSpec(s, B) for s, B in zip(specs, bases)]
    ad = make(specs, enabled=False)
    start = ad.render(res)
    for _ in range(10):
        out = ad.step(res, mot)
        assert out.status == "disabled"
        for h in HANDS:
            np.testing.assert_array_equal(out.theta[h].stiffness, start[h].stiffness)
            np.testing.assert_array_equal(out.theta[h].damping, start[h].damping)
            np.testing.assert_array_equal(out.theta[h].feedforward, start[h].feedforward)
            assert out.theta[h].rho == 1.0
    assert not out.specs[0].band_held and out.specs[0].force_predicted == out.specs[0].force_measured == 9.0


# ---------------------------------------------------------------------------- robustness
def _check_bounds(ad, out):
    lo_t, hi_t = IMP.kp_trans_bounds_n_m
    lo_r, hi_r = IMP.kp_rot_bounds_nm_rad
    for i, s in enumerate(ad.specs):
        k = out.specs[i].stiffness
        lo, hi = (lo_t, hi_t) if s.space == "translational" else (lo_r, hi_r)
        assert math.isfinite(k) and lo - 1e-9 <= k <= hi + 1e-9
        umax = ad.params.u_max_n if s.space == "translational" else ad.params.u_max_nm
        assert np.all(np.isfinite(out.specs[i].feedforward)) and np.all(np.abs(out.specs[i].feedforward) <= umax + 1e-9)
    for h in HANDS:
        th = out.theta[h]
        assert np.all(np.isfinite(th.stiffness)) and np.all(np.isfinite(th.damping)) and np.all(np.isfinite(th.feedforward))
        assert ad.params.rho_min - 1e-12 <= th.rho <= 1.0 + 1e-12 and out.rho[h] == th.rho


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("field", ["e_cond", "e_nom_h", "e_cond_h", "dr_drho_h", "twist", "wrench_est"])
def test_non_finite_motion_keeps_parameters_and_flags(field, bad):
    """A NaN/inf in any motion vector: parameters unchanged, θ finite, input_invalid set."""
    specs, bases, mot = _all_kinds_case()
    res = [ResolvedSpec(s, B) for s, B in zip(specs, bases)]
    ad = make(specs)
    ad.step(res, mot)
    ks = [ad.stiffness(i) for i in range(4)]
    rho = ad.rho("right")
    broken = dict(mot)
    m = mot["right"]
    vals = {f: getattr(m, f).copy() for f in ("e_cond", "e_nom_h", "e_cond_h", "dr_drho_h", "twist", "wrench_est")}
    vals[field][1] = bad
    broken["right"] = HandMotionState(**vals)
    out = ad.step(res, broken)
    assert out.input_invalid and out.status == "input_invalid" and field in out.invalid_reason
    assert [ad.stiffness(i) for i in range(4)] == ks and ad.rho("right") == rho
    _check_bounds(ad, out)
    # a valid step afterwards works again
    assert ad.step(res, mot).status == "optimal"


def test_inconsistent_inputs_keep_parameters_and_flag():
    """Wrong spec list, bad bases, missing hand or misshapen vectors never change parameters or give NaN."""
    specs, bases, mot = _all_kinds_case()
    res = [ResolvedSpec(s, B) for s, B in zip(specs, bases)]
    ad = make(specs)
    ad.step(res, mot)
    last = ad.step(res, mot)
    ks = [ad.stiffness(i) for i in range(4)]
    cases = [
        res[:3],  # a spec missing
        [res[1], res[0], res[2], res[3]],  # wrong order
        [ResolvedSpec(specs[0], np.zeros((3, 1)))] + res[1:],  # zero-length basis
        [ResolvedSpec(specs[0], np.zeros((3, 0)))] + res[1:],  # no columns
        [ResolvedSpec(specs[0], np.full((3, 1), np.nan))] + res[1:],
        [ResolvedSpec(specs[0], np.array([[1.0], [1.0], [0.0]]))] + res[1:],  # not unit
        [ResolvedSpec(specs[0], plane((0, 0, 1)))] + res[1:],  # dimension changed mid-contract
        [ResolvedSpec(specs[0], np.eye(3)[:, :1].ravel())] + res[1:],  # wrong shape
    ]
    for bad in cases:
        out = ad.step(bad, mot)
        assert out.input_invalid and out.invalid_reason
        assert [ad.stiffness(i) for i in range(4)] == ks
        _check_bounds(ad, out)
        for h in HANDS:
            np.testing.assert_array_equal(out.theta[h].stiffness, last.theta[h].stiffness)
        assert all(math.isnan(sp.force_measured) for sp in out.specs)
    for bad_mot in ({"left": mot["left"]}, {**mot, "right": motion(e_cond=np.zeros(5))}, {**mot, "left": None}):
        out = ad.step(res, bad_mot)
        assert out.input_invalid
        assert [ad.stiffness(i) for i in range(4)] == ks


def test_extreme_inputs_keep_parameters_in_bounds():
    """Huge but finite errors, velocities and wrenches over many steps keep every parameter finite and in bounds."""
    rng = np.random.default_rng(11)
    specs, bases, _ = _all_kinds_case()
    specs = specs + [spec(4, "left", "translational", "tracking", f_min=-3.0, f_max=3.0,
                          channels=("gain", "reference", "feedforward"))]
    bases = bases + [col(1, 1, 0)]
    res = [ResolvedSpec(s, B) for s, B in zip(specs, bases)]
    ad = make(specs)
    for _ in range(60):
        scale = 10.0 ** rng.uniform(-6, 6)
        mot = {h: motion(*(rng.normal(scale=scale, size=6) for _ in range(6))) for h in HANDS}
        out = ad.step(res, mot)
        assert out.status in ("optimal", "solver_failed")
        _check_bounds(ad, out)


def test_solver_failure_keeps_theta_and_reports(monkeypatch):
    """A failing solver is wrapped: zero step (θ kept), status solver_failed with the error text —
    the direct DAQP call, and a solver reached through qpsolvers alike."""
    def boom(*a, **kw):
        raise RuntimeError("solver exploded")

    specs, bases, mot = _all_kinds_case()
    res = [ResolvedSpec(s, B) for s, B in zip(specs, bases)]
    ad = make(specs)
    before = ad.render(res)
    monkeypatch.setattr(qp_module.daqp_module(), "solve", boom)
    out = ad.step(res, mot)
    assert out.status == "solver_failed" and "solver exploded" in out.solver_error
    for h in HANDS:
        np.testing.assert_array_equal(out.theta[h].stiffness, before[h].stiffness)
    assert [sp.stiffness for sp in out.specs] == [300.0, 10.0, 300.0, 300.0]
    # a solver reached through qpsolvers: its errors are wrapped the same way
    monkeypatch.setattr(qp_module.qpsolvers, "solve_problem", boom)
    with pytest.raises(SolverError, match="solver exploded"):
        qp_module._solve_qpsolvers(ad._layout, "daqp")


def test_the_direct_daqp_call_solves_what_qpsolvers_solves_bit_for_bit():
    """The default path calls DAQP directly with the arrays qpsolvers would build: the same solution,
    to the last bit, on every step of the 6-spec bench case (so results did not move with it)."""
    from kpid.kernel.adaptation import bench

    seen = []
    real = qp_module._solve_daqp

    def both(layout):
        x = real(layout)
        seen.append(np.array_equal(x, qp_module._solve_qpsolvers(layout, "daqp")))
        return x

    with pytest.MonkeyPatch.context() as m:
        m.setattr(qp_module, "_solve_daqp", both)
        bench.run(bench.six_spec_case, 200)
    assert len(seen) >= 200 and all(seen)


def test_step_times_come_from_the_injected_clock():
    """solve_time_us and step_time_us are measured with the injected clock_ns (measurement only)."""
    ticks = iter(range(0, 10**9, 1000))
    specs, bases, mot = _all_kinds_case()
    ad = AdaptationStep(IMP, AdaptationParams(), clock_ns=lambda: next(ticks))
    ad.start(specs)
    out = ad.step([ResolvedSpec(s, B) for s, B in zip(specs, bases)], mot)
    assert out.solve_time_us == 1.0 and out.step_time_us == 3.0
    assert out.solver == "daqp"


# ---------------------------------------------------------------------------- rendering
def test_stiffness_follows_rotating_direction():
    """Contract-frame stiffness: when the tangent rotates, the rendered K's stiff axis rotates with it."""
    specs = [spec(0, req="compliant")]
    ad = make(specs)
    for _ in range(30):
        ad.step([ResolvedSpec(specs[0], col(1, 0, 0))], {"left": motion()})
    k = ad.stiffness(0)
    for ang in np.linspace(0, 2 * np.pi, 7):
        d = np.array([math.cos(ang), math.sin(ang), 0.0])
        K = ad.render([ResolvedSpec(specs[0], d.reshape(3, 1))])["left"].stiffness[TRANS, TRANS]
        assert d @ K @ d == pytest.approx(k)
        perp = np.array([-d[1], d[0], 0.0])
        assert perp @ K @ perp == pytest.approx(300.0)
        np.testing.assert_allclose(K, K.T)


def test_overlapping_specs_are_orthogonalised_in_spec_order():
    """Spec 0's direction keeps its own stiffness; an overlapping later plane takes only the rest of it."""
    specs = [spec(0, req="compliant"), spec(1, req="constrained", f_max=100.0)]
    ad = make(specs, dk_max_per_step_trans_n_m=1000.0)
    res = [ResolvedSpec(specs[0], col(1, 0, 0)), ResolvedSpec(specs[1], plane((0, 0, 1)))]  # x lies in the xy plane
    for _ in range(30):
        out = ad.step(res, {"left": motion()})
    K = out.theta["left"].stiffness[TRANS, TRANS]
    np.testing.assert_allclose(K, K.T, atol=1e-12)
    np.testing.assert_allclose(np.diag(K), [out.specs[0].stiffness, 300.0, 300.0], atol=1e-9)
    assert out.specs[0].stiffness == pytest.approx(100.0, abs=1.0)
    assert np.all(np.linalg.eigvalsh(out.theta["left"].damping) >= -1e-9)


def test_subspace_lower_bound_without_measured_force_uses_commanded_wrench_direction():
    """f_min on a 2-D norm with no measured force: the row is linearised along the commanded wrench."""
    B = plane((0, 0, 1))
    s = spec(0, f_min=3.0, channels=("feedforward",))
    e_dir = B @ np.array([0.6, -0.8])
    ad = make([s])
    sp = ad.step([ResolvedSpec(s, B)], {"left": motion(e_cond=six(0.01 * e_dir))}).specs[0]
    assert sp.force_predicted == pytest.approx(3.0, abs=1e-4)
    np.testing.assert_allclose(sp.force_predicted_vec, 3.0 * np.array([0.6, -0.8]), atol=1e-4)


def test_start_rejects_malformed_specs():
    """start() raises ValidationError naming the spec and field for an unknown hand, channel or inverted band."""
    from kpid.errors import ValidationError

    ad = AdaptationStep(IMP, AdaptationParams())
    for bad, where in [
        (spec(0, hand="middle"), "specs[0].hand"),
        (spec(0, channels=("gain", "magic")), "specs[0].channels"),
        (spec(0, channels=()), "specs[0].channels"),
        (spec(0, f_min=3.0, f_max=1.0), "specs[0]"),
        (spec(0, req="fast"), "specs[0].requirement"),
        (spec(0, f_max=math.nan), "specs[0].f_max"),
    ]:
        with pytest.raises(ValidationError) as ei:
            ad.start([bad])
        assert ei.value.issues[0][0] == where


def test_render_rejects_invalid_bases():
    """render() raises ValueError for a basis that is not orthonormal (it never guesses)."""
    s = spec(0)
    ad = make([s])
    with pytest.raises(ValueError, match="orthonormal"):
        ad.render([ResolvedSpec(s, np.array([[2.0], [0.0], [0.0]]))])


def test_no_contract_renders_default_theta():
    """Without specs both hands get default stiffness, critical damping, ρ = 1, no feedforward."""
    ad = AdaptationStep(IMP, AdaptationParams())
    out = ad.step([], {})
    assert out.status == "no_contract" and out.specs == []
    for h in HANDS:
        np.testing.assert_allclose(np.diag(out.theta[h].stiffness), [300, 300, 300, 10, 10, 10])
        np.testing.assert_allclose(np.diag(out.theta[h].damping), 2 * np.sqrt([300, 300, 300, 0.1, 0.1, 0.1]))


def test_step_is_deterministic_and_leaves_an_unused_hand_at_defaults():
    """Same inputs ⇒ same θ and reports; a hand without specs keeps default θ while the other adapts."""
    specs, bases = _fd_case("disjoint")
    specs = [s for s in specs if s.hand == "left"]
    bases = bases[: len(specs)]
    res = [ResolvedSpec(s, B) for s, B in zip(specs, bases)]
    rng = np.random.default_rng(9)
    seq = [{"left": motion(*(rng.normal(scale=sc, size=6) for sc in (0.03, 0.03, 0.03, 0.01, 0.1, 10.0)))} for _ in range(10)]
    a, b = make(specs), make(specs)
    for m in seq:
        oa, ob = a.step(res, m), b.step(res, m)
        for h in HANDS:
            np.testing.assert_array_equal(oa.theta[h].stiffness, ob.theta[h].stiffness)
            np.testing.assert_array_equal(oa.theta[h].feedforward, ob.theta[h].feedforward)
        assert [s.force_predicted for s in oa.specs] == [s.force_predicted for s in ob.specs]
    np.testing.assert_array_equal(np.diag(oa.theta["right"].stiffness), [300, 300, 300, 10, 10, 10])
    assert np.all(oa.theta["right"].feedforward == 0.0) and oa.rho["right"] == 1.0
    assert not np.allclose(oa.theta["left"].stiffness, oa.theta["right"].stiffness)


def test_an_untrusted_wrench_estimate_holds_the_hands_parameters():
    """The winch case, but the estimator cannot resolve the wrench (a joint at its limit): the
    hand's stiffness and ρ stay where they were — no ρ collapse on a phantom force — and the
    spec says why; trusted again, it adapts as before."""
    specs, bases, m = _winch_case()
    ad = make(specs)
    res = [ResolvedSpec(s, B) for s, B in zip(specs, bases)]
    m.wrench_trusted, m.wrench_confidence = False, 0.04
    for _ in range(5):
        out = ad.step(res, {"left": m})
        assert out.rho["left"] == 1.0 and out.specs[0].stiffness == pytest.approx(300.0)
        assert out.specs[0].reason.startswith("wrench estimate not trusted (confidence 0.04")
    m.wrench_trusted, m.wrench_confidence = True, 1.0
    out = ad.step(res, {"left": m})
    assert out.rho["left"] < 1.0 and out.specs[0].stiffness > 300.0 and out.specs[0].reason == ""


def test_a_band_missed_while_a_joint_is_at_its_limit_is_unattainable_for_that_reason():
    """A constrained spec over its cap while the limit guard acts on the elbow: flagged
    unattainable with the joint named; within its band it is not."""
    sp = [spec(0, f_max=25.0)]
    ad = make(sp)
    res = [ResolvedSpec(sp[0], col(1, 0, 0))]
    m = motion(wrench=six((40.0, 0.0, 0.0)))
    m.limit_joints = ("left_elbow",)
    out = ad.step(res, {"left": m})
    assert out.specs[0].unattainable and out.specs[0].reason == "joint limit: left_elbow"
    m2 = motion(wrench=six((10.0, 0.0, 0.0)))
    m2.limit_joints = ("left_elbow",)
    out = ad.step(res, {"left": m2})
    assert not out.specs[0].unattainable and out.specs[0].reason == ""
