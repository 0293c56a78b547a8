"""A compiled contract shipped as plain data (issue 15 §1): the daemon's gateway compiles, the
impedance process restores. The restored plan must step bit for bit like the compiled one, and
decoding must run nothing a payload names."""

from __future__ import annotations

import math

import msgspec
import numpy as np
import pytest

from kpid.kernel.motion.codec import Arr, CoreCodecError, Obj, core_from_data, core_to_data
from kpid.kernel.plan import compile_contract
from kpid.kernel.plan_codec import VERSION, PlanCodecError, PlanData, pack_plan, unpack_plan
from kpid.kernel.so3 import exp_so3
from kpid.wire import Contract

R0 = exp_so3(np.array([0.1, -0.2, 0.3]))
PALMS = {"right": (np.array([0.25, -0.20, -0.05]), R0), "left": (np.array([0.25, 0.20, -0.05]), R0.T.copy())}
FRAMES = {"world": (np.eye(3), np.zeros(3)), "pelvis": (exp_so3(np.array([0.0, 0.05, 0.0])), np.zeros(3)),
          "torso": (exp_so3(np.array([0.0, 0.0, 0.1])), np.array([0.0, 0.0, 0.1]))}

WPDOS = {"id": "wpdos", "motions": {"right": {"type": "waypoints", "frame": "pelvis", "waypoints": [
    {"pos_m": [0.3, -0.15, -0.1], "time_s": 1.0}, {"pos_m": [0.3, -0.15, -0.08], "time_s": 3600.0}]}}, "specs": []}
MOTIONS = {
    "hold": {"type": "hold"},
    "hold_target": {"type": "hold", "target_pos_m": [0.3, -0.2, 0.0], "frame": "torso"},
    "line": {"type": "line", "offset_m": [0.05, 0.0, 0.02], "duration_s": 1.5,
             "target_quat_wxyz": [0.9950042, 0.0998334, 0.0, 0.0]},
    "circle": {"type": "circle", "centre_m": [0.25, -0.2, 0.05], "axis": [1.0, 0.0, 0.0], "revolutions": 1.5,
               "rate_rad_s": 1.0, "frame": "pelvis", "keep_orientation": False},
    "waypoints": {"type": "waypoints", "frame": "right_palm", "waypoints": [
        {"pos_m": [0.02 * k, 0.01 * (k % 3), 0.0], "time_s": 0.4 * (k + 1),
         **({"quat_wxyz": [0.9950042, 0.0, 0.0998334, 0.0]} if k % 4 == 1 else {})} for k in range(40)]},
    "stream": {"type": "stream", "staleness_s": 0.2},
}
SPECS = [{"hand": "right", "direction": {"kind": "axis", "axis": [0, 0, 1], "frame": "pelvis"},
          "requirement": "constrained", "force_range": [None, 20.0], "channels": ["gain"]}]


def _contract(doc: dict) -> Contract:
    return msgspec.convert(doc, Contract)


def _same_sample(a, b) -> bool:
    return all(np.array_equal(x, y) for x, y in zip((a.pos, a.rot, a.dpos_ds, a.omega_ds),
                                                    (b.pos, b.rot, b.dpos_ds, b.omega_ds)))


@pytest.mark.parametrize("kind", sorted(MOTIONS))
def test_a_restored_plan_samples_bit_for_bit_like_the_compiled_one(kind):
    """Every motion type: sample, tangent, normal hint and the nearest-point phase of the restored
    core equal the compiled core's exactly at phases before, inside and after the motion; the
    plan's id, flags, durations and specs come back too."""
    c = _contract({"id": f"c-{kind}", "motions": {"right": MOTIONS[kind], "left": {"type": "hold"}},
                   "specs": SPECS, "timeout_s": 30.0})
    plan = compile_contract(c, PALMS, FRAMES, 2.5)
    back = unpack_plan(pack_plan(plan, c.specs))
    assert (back.contract_id, back.moving, back.duration_s, back.timeout_s, back.open_ended) == (
        plan.contract_id, plan.moving, plan.duration_s, plan.timeout_s, plan.open_ended)
    assert [(s.hand, s.requirement, s.f_max, s.channels) for s in back.specs] == [
        (s.hand, s.requirement, s.f_max, s.channels) for s in plan.specs]
    rng = np.random.default_rng(3)
    for h in ("left", "right"):
        a, b = plan.cores[h], back.cores[h]
        assert type(a) is type(b) and a.s_end == b.s_end
        end = a.s_end if math.isfinite(a.s_end) else 5.0
        for s in np.linspace(-0.5, end + 0.5, 400).tolist():
            assert _same_sample(a.sample(s), b.sample(s)), (h, s)
            ta, tb = a.tangent(s), b.tangent(s)
            assert (ta is None) == (tb is None) and (ta is None or np.array_equal(ta, tb))
            na, nb = a.normal_hint(s), b.normal_hint(s)
            assert (na is None) == (nb is None) and (na is None or np.array_equal(na, nb))
            p = PALMS[h][0] + rng.normal(scale=0.02, size=3)
            assert a.direction_phase(p, s) == b.direction_phase(p, s)


def test_the_issues_3600_s_path_ships_its_bounded_grid_and_restores_without_recomputing():
    """The issue's contract (compiled without validation, which rejects it): its plan carries the
    capped 4,096-point grid as one array; restoring it builds no per-segment table until a
    sample needs one."""
    c = _contract(WPDOS)
    plan = compile_contract(c, PALMS, FRAMES, 0.0)
    data = pack_plan(plan, c.specs)
    back = unpack_plan(data).cores["right"]
    assert len(back.grid_s_list) == 4096 and len(data) < 200_000
    assert back._segs == {} and back._slerps == {}
    assert _same_sample(back.sample(1800.0), plan.cores["right"].sample(1800.0))
    assert set(back._segs) == {1}


def test_a_stream_core_compiled_ahead_starts_its_clock_when_applied():
    """The gateway compiles at its time; restart_at moves the stream's start to the apply time (the
    phase is time since then); once it has targets it refuses, naming the count."""
    c = _contract({"id": "s", "motions": {"right": MOTIONS["stream"]}, "specs": []})
    core = unpack_plan(pack_plan(compile_contract(c, PALMS, FRAMES, 1.0), c.specs)).cores["right"]
    assert core.t0 == 1.0 and not core.stale(1.1)
    core.restart_at(5.0)
    assert core.t0 == 5.0 and not core.stale(5.1) and core.stale(5.3)
    assert core.push(5.05, PALMS["right"][0] + 0.01, now=5.05) == "accepted"
    with pytest.raises(Exception, match="accepted targets already.*1"):
        core.restart_at(6.0)



def test_decoding_refuses_a_class_outside_the_allow_list_naming_it():
    """Unlike pickle nothing a payload names is run: an unknown class, a dtype other than float64 /
    int64 / bool, a field a class does not ship, a dunder field: each a CoreCodecError naming it."""
    core = compile_contract(_contract({"id": "w", "motions": {"right": MOTIONS["waypoints"]}, "specs": []}),
                            PALMS, FRAMES, 0.0).cores["right"]
    good = core_to_data(core)
    with pytest.raises(CoreCodecError, match="class not allowed.*'os.system'"):
        core_from_data(Obj("os.system", {}))
    bad = Obj(good.cls, {**good.fields, "_grid_s": Arr("|O", [1], b"\0" * 8)})
    with pytest.raises(CoreCodecError, match=r"core\._grid_s: array dtype not allowed.*'\|O'"):
        core_from_data(bad)
    with pytest.raises(CoreCodecError, match="WaypointsCore has no shipped field.*'sample'"):
        core_from_data(Obj(good.cls, {**good.fields, "sample": 1.0}))
    hold = core_to_data(compile_contract(_contract({"id": "h", "motions": {"right": {"type": "hold"}}, "specs": []}),
                                         PALMS, FRAMES, 0.0).cores["right"])
    with pytest.raises(CoreCodecError, match="field not allowed.*'__class__'"):
        core_from_data(Obj(hold.cls, {**hold.fields, "__class__": "x"}))
    with pytest.raises(CoreCodecError, match="bytes do not make shape.*\\[5, 3\\]"):
        core_from_data(Obj(good.cls, {**good.fields, "_grid_p": Arr("<f8", [5, 3], b"\0" * 8)}))
    with pytest.raises(CoreCodecError, match="not a motion core.*'MotionSample'"):
        core_from_data(good.fields["_end"])


def test_bytes_that_are_not_a_plan_of_this_version_are_refused():
    c = _contract({"id": "h", "motions": {"right": {"type": "hold"}}, "specs": []})
    plan = compile_contract(c, PALMS, FRAMES, 0.0)
    with pytest.raises(PlanCodecError, match="not a compiled plan"):
        unpack_plan(b"{not a plan")
    d = msgspec.msgpack.decode(pack_plan(plan, c.specs), type=PlanData)
    with pytest.raises(PlanCodecError, match=f"version {VERSION + 1}, this kpid reads {VERSION}"):
        unpack_plan(msgspec.msgpack.encode(msgspec.structs.replace(d, version=VERSION + 1)))
    with pytest.raises(PlanCodecError, match="a core and a moving flag for each"):
        unpack_plan(msgspec.msgpack.encode(msgspec.structs.replace(d, cores={"right": d.cores["right"]})))
