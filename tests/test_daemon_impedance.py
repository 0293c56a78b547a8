"""The impedance process' tick logic in one process: modes, faults and their damping command.

The test plays the other processes: it steps a MujocoBackend in simulated time (a fake host clock),
writes its LowState into the ``lowstate`` slot, feeds the LowCmd the impedance tick writes back
into the backend, and writes the supervisor's ``ctl`` and the estimator's ``wrench`` slots itself.
"""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest

from kpid.backend.lowlevel import LowCmd
from kpid.daemon import layout as L
from kpid.daemon.convert import rec_to_cmd, state_to_rec
from kpid.daemon.impedance_proc import ImpedanceChild
from kpid.daemon.proc import ChildSpec
from kpid.daemon.seqlock import Record
from kpid.daemon.shm import Arena
from kpid.motor_order import ARMS

T0 = 10_000_000_000  # host clock at the backend's reset [ns]
DT = 2_000_000


class Rig:
    def __init__(self, tag: str, config_path: str | None = None):
        from kpid.backend.mujoco_backend import MujocoBackend
        from kpid.config import load_config

        self.arena = Arena.create(f"kpidtest-{tag}-{os.getpid()}", L.regions())
        self.sh = L.Shared(self.arena)
        self.ctl = Record(L.CTL)
        self.ctl["epoch_ns"][0] = T0
        self.sh.ctl.write(self.ctl)
        cfg = load_config(config_path)
        self.be = MujocoBackend(cfg.model_path(), cfg.sim, palms=dict(cfg.model.palms))
        self.be.reset(t0_ns=T0)
        self.imp = ImpedanceChild(ChildSpec(name="impedance", shm_name=self.arena.name, config_path=config_path))
        self.imp.clock = lambda: self.now  # the damping command's write time on the test's clock
        self.imp.setup()
        self.now = T0
        self.rec = Record(L.LOWSTATE)
        self.cmd = LowCmd()
        self.freeze_state = False
        self.freeze_sim = False  # a paused simulator: neither its clock nor its state moves
        self.bst = Record(L.BACKEND)
        self.events_seen = 0

    def set_ctl(self, **kw) -> None:
        for k, v in kw.items():
            self.ctl[k][0] = v
        self.sh.ctl.write(self.ctl)
        self.imp.refresh_ctl()
        self.imp._on_ctl(self.now)  # noqa: SLF001

    def tick(self, n: int = 1, mutate=None) -> None:
        for _ in range(n):
            self.now += DT
            if not self.freeze_sim:
                self.be.advance(self.now)
                self.bst["sim_clock_ns"][0] = self.be.t_ns  # the simulator's clock, as the backend reports it
                self.sh.backend.write(self.bst)
            s = self.be.read_state()
            if not self.freeze_state and not self.freeze_sim:
                state_to_rec(s, self.rec)
                if mutate is not None:
                    mutate(self.rec)
                self.sh.lowstate.write(self.rec)
            self.imp.step(self.now)
            if self.sh.lowcmd.read_new():
                rec_to_cmd(self.sh.lowcmd.local, self.cmd)
                self.be.write_command(self.cmd, self.now)

    def events(self) -> list[dict]:
        out = [json.loads(p) for _, _, _, p in self.sh.events["impedance"].pop_all()]
        self.all = getattr(self, "all", []) + out
        return out

    def command(self) -> Record:
        self.sh.lowcmd.read()
        return self.sh.lowcmd.local

    def close(self) -> None:
        self.imp.close()
        self.sh.close()


@pytest.fixture
def rig(request):
    r = Rig(request.node.name[:20])
    yield r
    r.close()


def arms(x):
    return np.asarray(x)[ARMS]


def assert_damping(cmd: Record, kd: float = 2.0) -> None:
    assert cmd.get_int("damping") == 1
    assert np.all(arms(cmd["kp"]) == 0.0) and np.all(arms(cmd["kd"]) == kd) and np.all(arms(cmd["tau"]) == 0.0)
    assert np.all(arms(cmd["mode"]) == 1) and np.all(np.isfinite(cmd["q"]))


def test_starts_idle_damping_then_auto_enable_holds_the_measured_pose(rig):
    """Without auto-enable the arms get the damping command (idle); with it, the first tick with a
    LowState goes to hold at the measured palm pose (zero pose error: no pull anywhere)."""
    rig.tick(3)
    assert rig.imp.mode == "idle"
    assert_damping(rig.command())
    rig.set_ctl(auto_enable=1)
    rig.imp.auto_enable = True
    rig.tick(2)
    assert rig.imp.mode == "hold" and rig.command().get_int("damping") == 0
    ev = rig.events()
    assert [e["kind"] for e in ev] == ["mode_changed"] and ev[0]["detail"] == {"from": "idle", "to": "hold"}
    ref = rig.imp.k.reference["right"].target.pos
    palm = rig.imp.k.kin.palms["right"].pos
    assert np.linalg.norm(ref - palm) < 2e-3


@pytest.fixture
def holding(rig):
    rig.set_ctl(auto_enable=1)
    rig.imp.auto_enable = True
    rig.tick(20)
    assert rig.imp.mode == "hold"
    rig.events()
    return rig


def test_nan_in_the_lowstate_faults_and_damps_in_that_tick(holding):
    """A NaN joint position: the same tick writes the damping command and a fault event; the mode
    stays fault (enable refused) until reset, which holds again."""
    rig = holding

    def nan(rec):
        rec["q"][17] = np.nan

    rig.tick(1, mutate=nan)
    assert rig.imp.mode == "fault"
    assert_damping(rig.command())
    ev = [e for e in rig.events() if e["kind"] == "fault"]
    assert ev and ev[0]["reason"] == "non-finite robot state" and ev[0]["detail"]["damping_ns"] == rig.now
    rig.tick(5)
    assert rig.imp.mode == "fault"
    rig.set_ctl(mode_cmd_seq=1, mode_cmd=L.CMD_CODE["enable"])
    assert rig.imp.mode == "fault" and rig.imp.cmd_ok is False and "reset" in rig.imp.cmd_reason
    rig.set_ctl(mode_cmd_seq=2, mode_cmd=L.CMD_CODE["reset"])
    assert rig.imp.mode == "hold" and rig.imp.cmd_ok
    rig.tick(2)
    assert rig.command().get_int("damping") == 0


def test_stale_lowstate_faults_after_stale_state_s(holding):
    """LowState that stops arriving: fault once it is older than safety.stale_state_s, not before."""
    rig = holding
    n = int(round(rig.imp.cfg.safety.stale_state_s * 500))  # ticks of 2 ms in the limit
    rig.freeze_state = True
    rig.tick(n - 5)  # 10 ms short of the limit: still fine
    assert rig.imp.mode == "hold"
    rig.tick(10)
    assert rig.imp.mode == "fault" and "LowState is" in rig.imp.fault_reason
    assert_damping(rig.command())


def test_stale_lowstate_is_judged_on_the_simulators_clock(holding):
    """On the simulated robot a paused simulator (neither its clock nor its LowState moves, as on a
    busy machine) is a slow simulator: no fault however long the pause; a LowState lost while the
    simulator runs on is stale after stale_state_s of simulated time, as the fault names."""
    rig = holding
    n = int(round(rig.imp.cfg.safety.stale_state_s * 500))
    rig.freeze_sim = True
    rig.tick(5 * n)  # five times the limit of wall-clock time without a new state
    assert rig.imp.mode == "hold" and rig.command().get_int("damping") == 0
    rig.freeze_sim = False
    rig.tick(5)
    assert rig.imp.mode == "hold"
    rig.freeze_state = True  # the simulator runs, its states are lost
    rig.tick(n - 5)
    assert rig.imp.mode == "hold"
    rig.tick(10)
    assert rig.imp.mode == "fault" and "LowState is" in rig.imp.fault_reason


def test_the_real_g1_keeps_its_wall_clock_stale_state_limit(tmp_path):
    """backend = "g1" (configs/g1.toml): the LowState's age is the monotonic clock's, limit 50 ms as
    before: a paused simulator clock does not hide a robot gone quiet."""
    from kpid.resources import configs_dir

    cfg = configs_dir() / "g1.toml"
    r = Rig("g1stale", str(cfg))
    try:
        assert r.imp.cfg.backend == "g1" and r.imp.cfg.safety.stale_state_s == 0.05
        r.set_ctl(auto_enable=1)
        r.imp.auto_enable = True
        r.tick(20)
        assert r.imp.mode == "hold"
        r.freeze_sim = True  # nothing moves, as when the robot's state stops arriving
        r.tick(25 - 3)  # 44 ms
        assert r.imp.mode == "hold"
        r.tick(6)  # 56 ms
        assert r.imp.mode == "fault" and "LowState is" in r.imp.fault_reason and "limit 50 ms" in r.imp.fault_reason
    finally:
        r.close()


def test_joint_speed_wrench_and_palm_speed_limits_fault(rig):
    """An arm joint faster than max_joint_speed_rad_s faults; so does a calibrated wrench estimate
    above max_wrench_n (an uncalibrated one does not), and a palm faster than max_palm_speed_m_s."""
    rig.set_ctl(auto_enable=1)
    rig.imp.auto_enable = True
    rig.tick(10)

    def fast(rec):
        rec["dq"][26] = 21.0  # right wrist roll: about the forearm, the palm point barely moves

    rig.tick(1, mutate=fast)
    assert rig.imp.mode == "fault" and "joint speed" in rig.imp.fault_reason
    rig.set_ctl(mode_cmd_seq=1, mode_cmd=L.CMD_CODE["reset"])  # the joint is still that fast: refused
    assert rig.imp.mode == "fault" and not rig.imp.cmd_ok and "joint speed" in rig.imp.cmd_reason
    rig.tick(1)  # the joint is back under the limit
    rig.set_ctl(mode_cmd_seq=2, mode_cmd=L.CMD_CODE["reset"])
    assert rig.imp.mode == "hold" and rig.imp.cmd_ok
    w = Record(L.WRENCH)
    w["right"][:] = (0.0, 200.0, 0.0, 0.0, 0.0, 0.0)
    rig.sh.wrench.write(w)  # not calibrated yet
    rig.tick(3)
    assert rig.imp.mode == "hold"
    w["calibrated"][0] = 1
    rig.sh.wrench.write(w)
    rig.tick(1)
    assert rig.imp.mode == "fault" and "estimated force 200 N" in rig.imp.fault_reason
    w["right"][:] = 0.0
    rig.sh.wrench.write(w)
    rig.tick(1)  # the estimate is back under the limit
    rig.set_ctl(mode_cmd_seq=3, mode_cmd=L.CMD_CODE["reset"])
    assert rig.imp.mode == "hold"
    rig.tick(1)

    def swing(rec):
        rec["dq"][22] = 8.0  # right shoulder pitch: the palm moves at ~4 m/s

    rig.tick(1, mutate=swing)
    assert rig.imp.mode == "fault" and "palm speed" in rig.imp.fault_reason


def test_a_motor_fault_bit_faults_and_damps_naming_the_motor(holding):
    """LowState reporting a motor fault (a G1 driver's fault bits): fault and damping in that tick,
    the reason names the motor; reset is refused while the bit is still set, and works once it clears."""
    rig = holding

    def broken(rec):
        rec["motor_fault"][18] = 1.0  # left elbow

    rig.tick(1, mutate=broken)
    assert rig.imp.mode == "fault" and "motor fault" in rig.imp.fault_reason
    assert "left_elbow (18)" in rig.imp.fault_reason
    assert_damping(rig.command())
    rig.tick(3, mutate=broken)  # the bit stays set: reset is refused, naming the motor
    rig.set_ctl(mode_cmd_seq=1, mode_cmd=L.CMD_CODE["reset"])
    assert rig.imp.mode == "fault" and not rig.imp.cmd_ok and "left_elbow (18)" in rig.imp.cmd_reason
    rig.tick(1, mutate=broken)
    assert rig.imp.mode == "fault"
    assert_damping(rig.command())
    rig.tick(1)  # the bit clears
    rig.set_ctl(mode_cmd_seq=2, mode_cmd=L.CMD_CODE["reset"])
    rig.tick(2)
    assert rig.imp.mode == "hold"


def test_an_overheating_arm_motor_warns_then_the_robots_own_cut_off_faults(holding):
    """The simulated right elbow past ``[safety] motor_temp_warn_c``: one ``warning`` event through the
    impedance process, which keeps holding; past the simulated drivers' own cut-off the motor's
    winding-overheating bit faults and damps, the reason naming the motor and the bit."""
    rig = holding
    th = rig.be.thermal
    th.temperature_c[25] = 90.5
    rig.tick(10)  # a thermal step (10 ms) and the state latency
    ev = [e for e in rig.events() if e["kind"] == "warning"]
    assert len(ev) == 1 and rig.imp.mode == "hold"
    d = ev[0]["detail"]
    assert (d["cause"], d["motor"], d["index"], d["limit_c"]) == ("motor_temperature", "right_elbow", 25, 90.0)
    assert 90.0 <= d["temperature_c"] <= 90.5
    rig.tick(10)
    assert not [e for e in rig.events() if e["kind"] == "warning"]  # once
    th.temperature_c[25] = 110.5
    rig.tick(10)
    assert rig.imp.mode == "fault" and "right_elbow (25) [0x200 winding overheating]" in rig.imp.fault_reason
    assert_damping(rig.command())


def test_a_supervisor_fault_damps_in_the_next_tick_and_reset_waits_for_the_supervisor(holding):
    """ctl.fault (a dead loop process): damping and a fault event carrying the supervisor's notice
    time; reset is refused while the supervisor still reports the fault."""
    rig = holding
    noticed = rig.now
    rig.set_ctl(fault_seq=1, fault_code=1, fault_proc=L.PROCS.index("estimator"), fault_noticed_ns=noticed,
                fault_active=1)
    assert rig.imp.mode == "fault"
    assert_damping(rig.command())
    ev = [e for e in rig.events() if e["kind"] == "fault"][0]
    assert ev["reason"] == "estimator process died" and ev["detail"]["noticed_ns"] == noticed
    assert ev["detail"]["damping_ns"] - noticed < 50_000_000
    rig.set_ctl(mode_cmd_seq=1, mode_cmd=L.CMD_CODE["reset"])
    assert rig.imp.mode == "fault" and "supervisor" in rig.imp.cmd_reason
    rig.set_ctl(fault_active=0, mode_cmd_seq=2, mode_cmd=L.CMD_CODE["reset"])
    assert rig.imp.mode == "hold"


def test_every_process_the_supervisor_faults_is_a_fault_event_with_its_reason(holding):
    """Several loops silent at once (a stalled core): one fault event per process the supervisor
    names in ctl.fault_mask (the first trips the fault, the next is marked already_in_fault), each
    with the supervisor's reason from sup_info; a later bit is one more event."""
    rig = holding
    est, ada = L.PROCS.index("estimator"), L.PROCS.index("adaptation")
    rig.sh.sup_info.write(json.dumps({"faults": {"estimator": "process silent (no heartbeat for 180 ms)",
                                                 "adaptation": "process silent (no heartbeat for 170 ms)"}}).encode())
    rig.ctl["fault_codes"][est] = rig.ctl["fault_codes"][ada] = 2
    rig.set_ctl(fault_seq=2, fault_code=2, fault_proc=ada, fault_noticed_ns=rig.now, fault_active=1,
                fault_mask=(1 << est) | (1 << ada))
    assert rig.imp.mode == "fault"
    assert_damping(rig.command())
    ev = [e for e in rig.events() if e["kind"] == "fault"]
    assert [e["reason"] for e in ev] == ["estimator process silent", "adaptation process silent"]
    assert [e["detail"]["process"] for e in ev] == ["estimator", "adaptation"]
    assert "180 ms" in ev[0]["detail"]["why"] and "170 ms" in ev[1]["detail"]["why"]
    assert "already_in_fault" not in ev[0]["detail"] and ev[1]["detail"]["already_in_fault"] is True
    gw = L.PROCS.index("backend")
    rig.ctl["fault_codes"][gw] = 1
    rig.set_ctl(fault_seq=3, fault_mask=(1 << est) | (1 << ada) | (1 << gw))
    ev = [e for e in rig.events() if e["kind"] == "fault"]
    assert [e["reason"] for e in ev] == ["backend process died"]


def test_its_own_silence_enters_fault_without_a_second_event(holding):
    """The supervisor found the impedance process itself silent and published that fault: when the
    process runs again it enters fault (damping) without publishing the fault once more."""
    rig = holding
    imp = L.PROCS.index("impedance")
    rig.ctl["fault_codes"][imp] = 2
    rig.set_ctl(fault_seq=1, fault_code=2, fault_proc=imp, fault_noticed_ns=rig.now, fault_active=1, fault_mask=1 << imp)
    assert rig.imp.mode == "fault"
    assert_damping(rig.command())
    assert not [e for e in rig.events() if e["kind"] in ("fault", "mode_changed")]


def _contract(rig, c: dict, seq: int) -> None:
    """Put contract ``c`` into the slot as the gateway does: compiled against the anchor the impedance
    process published (kpid.daemon.offloop_compile), its plan beside its JSON."""
    from kpid.daemon.contract_slot import write_contract
    from kpid.daemon.offloop_compile import compile_for_impedance
    from kpid.wire import Contract, decode

    body = json.dumps(c).encode()
    rig.sh.kstate.read()
    plan, _s = compile_for_impedance(decode(body, Contract), rig.sh.kstate.local, (rig.now - T0) * 1e-9)
    write_contract(rig.sh.contract, seq, rig.now, body, plan)


LINE = {"version": 1, "id": "line-a", "specs": [],
        "motions": {"left": None, "right": {"type": "line", "offset_m": [0.04, 0.0, 0.0], "duration_s": 0.3}}}


def test_contract_applies_at_a_tick_completes_and_returns_to_hold(holding):
    """A contract in the slot is applied in the next tick (applied event with the accept time),
    the mode goes active, and when the line ends it completes and holds; the commanded arm
    torques do not jump at the switch."""
    rig = holding
    rig.tick(1)
    tau_before = arms(rig.command()["tau"]).copy()
    _contract(rig, LINE, 1)
    rig.tick(1)
    assert rig.imp.mode == "active" and rig.imp.applied_seq == 1
    assert np.abs(arms(rig.command()["tau"]) - tau_before).max() < 0.5
    ev = rig.events()
    applied = [e for e in ev if e["kind"] == "applied"][0]
    assert applied["contract_id"] == "line-a" and applied["detail"]["applied_ns"] == rig.now
    rig.tick(300)
    kinds = [e["kind"] for e in rig.events()]
    assert "completed" in kinds and rig.imp.mode == "hold" and rig.imp.applied_seq == 0


def test_a_contract_replacing_another_is_the_one_the_info_slot_names(holding):
    """Active with one contract, another replaces it (no change of mode): the info slot the
    supervisor's progress line reads names the new contract, not the first."""
    rig = holding
    slow = {"left": None, "right": {"type": "line", "offset_m": [0.05, 0, 0], "duration_s": 2.0}}
    _contract(rig, {**LINE, "motions": slow}, 1)
    rig.tick(5)
    assert json.loads(rig.sh.imp_info.read_bytes()[1])["contract_id"] == "line-a"
    _contract(rig, {**LINE, "id": "box-lift-1", "motions": slow}, 2)
    rig.tick(5)
    info = json.loads(rig.sh.imp_info.read_bytes()[1])
    assert rig.imp.mode == "active" and info["mode"] == "active" and info["contract_id"] == "box-lift-1"


def test_stop_goes_idle_and_refuses_contracts_hold_freezes_a_running_one(holding):
    """hold during a contract ends it at the current reference; stop damps (idle); a contract that
    reaches an idle impedance process is not applied (rejected event)."""
    rig = holding
    _contract(rig, {**LINE, "motions": {"left": None, "right": {"type": "line", "offset_m": [0.05, 0, 0],
                                                                  "duration_s": 2.0}}}, 1)
    rig.tick(50)
    assert rig.imp.mode == "active"
    rig.set_ctl(mode_cmd_seq=1, mode_cmd=L.CMD_CODE["hold"])
    assert rig.imp.mode == "hold" and rig.imp.k.plan is None
    rig.set_ctl(mode_cmd_seq=2, mode_cmd=L.CMD_CODE["stop"])
    assert rig.imp.mode == "idle"
    rig.tick(1)
    assert_damping(rig.command())
    rig.events()
    _contract(rig, {**LINE, "id": "late"}, 2)
    rig.tick(1)
    ev = rig.events()
    assert rig.imp.mode == "idle" and [e["kind"] for e in ev] == ["rejected"] and ev[0]["contract_id"] == "late"


def test_shutdown_phase_damps_whatever_the_mode(holding):
    """ctl.shutdown = DAMP: the damping command from the next tick on, even while holding."""
    rig = holding
    rig.set_ctl(shutdown=L.DAMP)
    rig.tick(1)
    assert_damping(rig.command())


def test_a_torque_clamp_saturated_longer_than_clamp_saturation_s_faults(holding):
    """A clamp that stays saturated (forced here on the kernel's last command) is tolerated for
    safety.clamp_saturation_s and then faults; a clamp that lets go in between restarts the count."""
    rig = holding
    k = rig.imp.k
    orig = k.control_tick
    saturate = {"on": True}

    def clamped_tick(*a):
        ok = orig(*a)
        k.last_commands["right"].clamped[:] = saturate["on"]
        return ok

    k.control_tick = clamped_tick
    limit = rig.imp.cfg.safety.clamp_saturation_s
    n = int(0.8 * limit * 500)  # 80 % of the limit, at 500 Hz
    rig.tick(n)
    saturate["on"] = False
    rig.tick(1)
    saturate["on"] = True
    rig.tick(n)  # 80 % again: the count restarted
    assert rig.imp.mode == "hold"
    rig.tick(int(0.3 * limit * 500))
    assert rig.imp.mode == "fault" and "clamp" in rig.imp.fault_reason
    assert_damping(rig.command())


def test_a_contract_that_cannot_run_from_here_is_refused_by_the_off_loop_compile(holding):
    """A circle whose centre is the hand itself (radius 0 from the current pose) cannot be compiled:
    the gateway's compile (against the pose the impedance process published) raises naming the
    field, so the contract never reaches the slot and the hold goes on."""
    from kpid.daemon.offloop_compile import compile_for_impedance
    from kpid.kernel.plan import PlanError
    from kpid.wire import Contract, decode

    rig = holding
    p = rig.imp.k.reference["right"].target.pos.tolist()  # the motion starts from the reference
    bad = {"version": 1, "id": "circle-here", "specs": [],
           "motions": {"left": None, "right": {"type": "circle", "centre_m": p, "axis": [0.0, 1.0, 0.0],
                                                "revolutions": 1.0, "rate_rad_s": 1.0, "frame": "world"}}}
    rig.sh.kstate.read()
    with pytest.raises(PlanError) as exc:
        compile_for_impedance(decode(json.dumps(bad).encode(), Contract), rig.sh.kstate.local, 0.0)
    assert exc.value.path == "motions.right.centre_m" and "axis" in exc.value.reason
    rig.tick(2)
    assert rig.imp.mode == "hold" and rig.command().get_int("damping") == 0


def test_a_contract_slot_without_a_compiled_plan_is_rejected_not_compiled_in_the_tick(holding):
    """The impedance process never compiles (issue 15 §1): a contract written without its plan
    (an old writer) is a ``rejected`` event saying so, and the hold goes on uncompiled."""
    rig = holding
    body = json.dumps({**LINE, "id": "raw"}).encode()
    rig.sh.contract.write(np.array([1, rig.now, len(body)], dtype=np.int64).tobytes() + body)
    rig.tick(2)
    rej = [e for e in rig.events() if e["kind"] == "rejected"]
    assert rej and "no compiled plan" in rej[0]["reason"]
    assert rig.imp.mode == "hold" and rig.command().get_int("damping") == 0 and rig.imp.k.compiles == 0


def test_a_second_fault_cause_while_in_fault_is_still_an_event(holding):
    """Already damping after a stale state, a dead estimator reported by the supervisor is a second
    fault event (marked already_in_fault); the mode stays fault."""
    rig = holding
    rig.freeze_state = True
    rig.tick(int(round(rig.imp.cfg.safety.stale_state_s * 500)) + 10)
    assert rig.imp.mode == "fault"
    rig.events()
    rig.set_ctl(fault_seq=1, fault_code=1, fault_proc=L.PROCS.index("estimator"), fault_noticed_ns=rig.now,
                fault_active=1)
    ev = rig.events()
    assert [e["kind"] for e in ev] == ["fault"] and ev[0]["detail"]["already_in_fault"] is True
    assert ev[0]["reason"] == "estimator process died" and rig.imp.mode == "fault"


def test_any_exception_in_the_tick_takes_the_damping_path(holding):
    """A KpidError from the kernel's tick with no contract pending, and an exception outside the
    kernel (here in the publication), both give the damping command and a kernel fault in that
    tick instead of killing the process; reset returns to hold."""
    from kpid.errors import KpidError

    rig = holding
    k = rig.imp.k
    orig = k.control_tick

    def boom(*_a):
        raise KpidError("a kernel bug")

    k.control_tick = boom
    rig.tick(1)
    assert rig.imp.mode == "fault" and "kernel error: KpidError: a kernel bug" in rig.imp.fault_reason
    assert_damping(rig.command())
    ev = [e for e in rig.events() if e["kind"] == "fault"]
    assert ev and ev[0]["detail"]["code"] == "kernel fault" and ev[0]["detail"]["damping_ns"] == rig.now
    k.control_tick = orig
    rig.tick(1)
    rig.set_ctl(mode_cmd_seq=1, mode_cmd=L.CMD_CODE["reset"])
    assert rig.imp.mode == "hold"
    rig.tick(2)
    assert rig.command().get_int("damping") == 0

    publish = rig.imp._publish

    def broken(_now):
        raise RuntimeError("shared memory went away")

    rig.imp._publish = broken
    rig.tick(1)
    rig.imp._publish = publish
    assert rig.imp.mode == "fault" and "impedance tick error: RuntimeError" in rig.imp.fault_reason
    assert_damping(rig.command())
    assert [e["detail"]["code"] for e in rig.events() if e["kind"] == "fault"] == ["kernel fault"]


def test_the_backend_loop_damps_and_closes_its_backend_on_any_exception(tmp_path):
    """An exception inside the backend's loop: the damping command goes to the backend, the backend
    is closed (the G1 backend's ramp-out), a fault event names the error, and the process ends with
    the error (the supervisor then faults the daemon)."""
    from kpid.backend.lowlevel import LowState
    from kpid.daemon.backend_proc import BackendChild

    class Fake:
        def __init__(self):
            self.t_ns, self.n, self.cmds, self.closed = 0, 0, [], False
            self.s = LowState()

        def advance(self, t):
            self.n += 1
            self.t_ns = t
            if self.n > 5:
                raise RuntimeError("physics exploded")

        def read_state(self):
            self.s.t_ns = self.t_ns
            return self.s

        def write_command(self, cmd, t):
            self.cmds.append((cmd.kp.copy(), cmd.kd.copy(), cmd.tau.copy()))

        def palm_wrench_truth(self, h):
            return np.zeros(6)

        palm_wrench_truth_kernel = palm_wrench_truth

        def close(self):
            self.closed = True

    arena = Arena.create(f"kpidtest-bfail-{os.getpid()}", L.regions())
    sh = L.Shared(arena)
    ctl = Record(L.CTL)
    ctl["epoch_ns"][0] = 1
    sh.ctl.write(ctl)
    fake = Fake()
    try:
        child = BackendChild(ChildSpec(name="backend", shm_name=arena.name, config_path=None))
        child.realtime = lambda: None  # never make the test process real-time
        child._open_mujoco = lambda: (fake, None, None, 0)
        with pytest.raises(RuntimeError, match="physics exploded"):
            child.run()
        assert fake.closed
        kp, kd, tau = fake.cmds[-1]
        assert np.all(arms(kp) == 0.0) and np.all(arms(kd) == 2.0) and np.all(arms(tau) == 0.0)
        ev = [json.loads(p) for _, _, _, p in sh.events["backend"].pop_all()]
        assert ev and ev[-1]["kind"] == "fault" and "physics exploded" in ev[-1]["reason"]
        child.close()
    finally:
        import gc

        gc.unfreeze()  # the child's loop froze the collector's generations (Child.ready)
        sh.close()
        arena.close()


def test_theta_from_the_adaptation_process_drives_the_running_contract_only(holding):
    """A θ record in the ``theta`` slot with the running contract's sequence number is what the
    kernel uses from the next tick (stiffness and ρ); one for another contract is ignored."""
    rig = holding
    _contract(rig, {**LINE, "motions": {"left": None, "right": {"type": "line", "offset_m": [0.05, 0, 0],
                                                                  "duration_s": 2.0}}}, 1)
    rig.tick(2)
    assert rig.imp.mode == "active" and rig.imp.applied_seq == 1
    th = Record(L.THETA)
    K = np.diag([700.0, 300.0, 300.0, 10.0, 10.0, 10.0])
    for seq, k_xx in ((2, 300.0), (1, 700.0)):
        th["seq"][0] = seq
        th["right.K"][:] = K.reshape(-1)
        th["right.D"][:] = (2.0 * np.sqrt(K)).reshape(-1)
        th["right.rho"][0] = 0.5
        th["right.ff"][:] = 0.0
        th["left.K"][:] = np.diag([300.0] * 3 + [10.0] * 3).reshape(-1)
        th["left.D"][:] = np.eye(6).reshape(-1)
        th["left.rho"][0] = 1.0
        rig.sh.theta.write(th)
        rig.tick(1)
        got = rig.imp.k.theta["right"].stiffness[0, 0]
        assert got == pytest.approx(k_xx), (seq, got)
    assert rig.imp.k.rho["right"] == 0.5


# -- issue 15 §1: the impedance tick never compiles ----------------------------------------------


def _no_compile(monkeypatch):
    """compile_contract raises wherever the impedance process could reach it."""
    import kpid.kernel.plan as plan_mod
    import kpid.runtime.kernel as kernel_mod

    def forbidden(*_a, **_k):
        raise AssertionError("compile_contract called in the impedance process")

    monkeypatch.setattr(kernel_mod, "compile_contract", forbidden)
    monkeypatch.setattr(plan_mod, "compile_contract", forbidden)


def test_the_anchor_the_gateway_compiles_from_is_the_kernels_start_pose_exactly(holding):
    """kstate carries each hand's start pose (the conditioned reference) and the frames as full
    matrices: while holding, what the gateway reads back is what the kernel would compile from."""
    from kpid.daemon.anchor import read_anchor

    rig = holding
    rig.tick(1)
    while rig.imp.tick % rig.imp.every != 1:  # the last tick published kstate (the frames move a little per tick)
        rig.tick(1)
    rig.sh.kstate.read()
    palms, frames = read_anchor(rig.sh.kstate.local)
    k = rig.imp.k
    for h, (pos, rot) in k.start_poses().items():
        assert np.array_equal(palms[h][0], pos) and np.array_equal(palms[h][1], rot)
    for name, (R, p) in k.frames().items():
        assert np.array_equal(frames[name][0], R) and np.array_equal(frames[name][1], p)


def test_the_largest_accepted_waypoints_contract_is_applied_without_compiling_in_the_tick(holding, monkeypatch):
    """256 waypoints over 600 s (the acceptance limits' maximum; its compile is the costliest there
    is) compiled as the gateway does, then applied with compile_contract forbidden: the tick applies
    it (active, applied event), the kernel's compile counter stays 0, and the restored core has built
    the tables of the one segment it sampled, not 256."""
    from kpid.wire import accept_contract

    rig = holding
    p0 = rig.imp.k.reference["right"].target.pos
    wps = [{"pos_m": (p0 + [0.01 * math.sin(0.3 * k), 0.0, 0.01 * math.cos(0.3 * k) - 0.01]).tolist(),
            "time_s": 600.0 * (k + 1) / 256} for k in range(256)]
    doc = {"version": 1, "id": "wp-max", "specs": [],
           "motions": {"left": None, "right": {"type": "waypoints", "frame": "world", "waypoints": wps}}}
    c, reply = accept_contract(json.dumps(doc).encode(), rig.imp.cfg.safety)
    assert c is not None, reply.errors
    _contract(rig, doc, 1)
    _no_compile(monkeypatch)
    rig.tick(3)
    k = rig.imp.k
    assert rig.imp.mode == "active" and rig.imp.applied_seq == 1 and k.compiles == 0
    assert [e["contract_id"] for e in rig.events() if e["kind"] == "applied"] == ["wp-max"]
    assert len(k.refgen["right"].core._segs) == 1
    assert json.loads(rig.sh.imp_info.read_bytes()[1])["kernel_compiles"] == 0


def test_a_contract_replacing_a_moving_one_starts_from_the_current_reference_without_a_jump(holding, monkeypatch):
    """Mid-motion replacement with a plan compiled from the anchor published up to 10 ms earlier: the
    reference has moved since, so the new core starts a few mm away; the replace blend absorbs that
    (it is active right after the apply), and the reference's step per tick across the switch stays
    what the motion's own speed gives, no jump."""
    rig = holding
    fast = {"left": None, "right": {"type": "line", "offset_m": [0.06, 0.0, 0.0], "duration_s": 0.6}}
    _contract(rig, {**LINE, "id": "first", "motions": fast}, 1)
    rig.tick(1)
    pos = [rig.imp.k.reference["right"].target.pos.copy()]
    for _ in range(120):  # into the line's fast middle; the anchor is from the last 100 Hz publication
        rig.tick(1)
        pos.append(rig.imp.k.reference["right"].target.pos.copy())
    while rig.imp.tick % rig.imp.every != 3:  # the anchor (kstate, every 5th tick) is 2 ticks old
        rig.tick(1)
        pos.append(rig.imp.k.reference["right"].target.pos.copy())
    second = {"left": None, "right": {"type": "line", "offset_m": [0.0, 0.0, 0.03], "duration_s": 0.5}}
    _contract(rig, {**LINE, "id": "second", "motions": second}, 2)  # compiled on the gateway's behalf
    _no_compile(monkeypatch)
    rig.tick(1)
    k = rig.imp.k
    assert k.contract_id == "second" and k.compiles == 0
    assert k.refgen["right"]._blend is not None  # the anchor was behind the moving reference
    pos.append(k.reference["right"].target.pos.copy())
    for _ in range(60):
        rig.tick(1)
        pos.append(k.reference["right"].target.pos.copy())
    steps = np.linalg.norm(np.diff(np.array(pos), axis=0), axis=1)
    before = steps[:115].max()  # the first line's fastest step (1.875 x 0.1 m/s x 2 ms)
    assert steps[115:].max() <= 1.2 * before, (steps[115:].max(), before)
