"""The daemon's small parts, in one process: loop timing, sd_notify, log records, snapshot packing,
the published state's shape, real-time setup warnings, command-line refusals."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from kpid.daemon import layout as L
from kpid.daemon import logrec, sdnotify, timing
from kpid.daemon.seqlock import Record
from kpid.daemon.timing import LoopTimer, TimingView, hist_percentile

REPO = Path(__file__).resolve().parents[1]


class FakeClock:
    def __init__(self, t0: int = 1_000_000_000):
        self.t = t0

    def __call__(self) -> int:
        return self.t

    def sleep(self, s: float) -> None:
        self.t += int(round(s * 1e9))


def test_loop_timer_counts_lateness_misses_and_skipped_releases():
    """Releases every P; a tick that ends after release + P is a miss; a wake-up after the next
    deadline skips the releases that passed (stalls) instead of running them late."""
    clk = FakeClock()
    P = 2_000_000
    b = np.zeros(timing.BLOCK_WORDS, dtype=np.int64)
    t = LoopTimer(b, P, t0_ns=clk.t + P, clock=clk, sleep=clk.sleep)
    r0 = t.wait()
    assert r0 == 1_000_000_000 + P and clk.t == r0  # slept to the release
    clk.t += 500_000
    assert t.done() == (500_000, P - 500_000, False)
    r1 = t.wait()
    assert r1 == r0 + P
    clk.t += 3 * P // 2  # overruns its deadline
    dur, slack, missed = t.done()
    assert missed and slack == -P // 2
    r2 = t.wait()  # woke 1 ms after release r1 + 2P: late, not skipped
    assert r2 == r1 + P and clk.t - r2 == P // 2
    clk.t += 100
    t.done()
    clk.t += 5 * P  # a long stall: releases r2+P .. passed
    r3 = t.wait()
    v = TimingView(b)
    assert v.stalls == 4 and r3 == r2 + 5 * P and v.misses == 1 and v.ticks == 3
    dur, late = v.recent()
    assert dur.tolist() == [500_000, 3 * P // 2, 100] and late.tolist() == [0, 0, P // 2]


def test_histogram_percentiles_are_within_a_bin_of_the_truth():
    """Whole-run percentiles from the log-spaced histogram are within one bin (~9 %) of numpy's."""
    rng = np.random.default_rng(3)
    x = rng.lognormal(np.log(200_000), 0.5, 20_000).astype(np.int64)
    h = np.zeros(timing.N_BINS, dtype=np.int64)
    for v in x:
        h[timing.bin_of(int(v))] += 1
    for q in (0.5, 0.99, 0.999):
        est, true = hist_percentile(h, q), np.percentile(x, 100 * q)
        assert true <= est <= true * 2 ** (1.0 / timing.BINS_PER_OCTAVE) * 1.001, (q, est, true)
    assert hist_percentile(np.zeros(timing.N_BINS), 0.5) == 0.0


def test_sd_notify_sends_a_datagram_to_notify_socket_and_reads_the_watchdog(tmp_path, monkeypatch):
    """READY=1 arrives on the AF_UNIX datagram socket named by $NOTIFY_SOCKET; without it nothing is
    sent; WATCHDOG_USEC gives a ping period of half the timeout."""
    path = str(tmp_path / "notify")
    srv = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    srv.bind(path)
    try:
        monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
        assert sdnotify.notify("READY=1") is False
        monkeypatch.setenv("NOTIFY_SOCKET", path)
        assert sdnotify.notify("READY=1")
        assert srv.recv(64) == b"READY=1"
        monkeypatch.setenv("WATCHDOG_USEC", "3000000")
        monkeypatch.delenv("WATCHDOG_PID", raising=False)
        assert sdnotify.watchdog_period_s() == 1.5
        monkeypatch.setenv("WATCHDOG_PID", "1")  # someone else's watchdog
        assert sdnotify.watchdog_period_s() is None
    finally:
        srv.close()


def test_motion_log_codes_come_from_the_wire_motion_types_and_keep_their_numbers():
    """Code 0 is "none/unknown", then kpid.wire.MOTION_TYPES in order; the codes already in logs
    never move (a new motion type is appended), and every code decodes back to its name."""
    from kpid.wire import MOTION_TYPES

    assert logrec.MOTIONS == ("", *MOTION_TYPES)
    assert {m: logrec.MOTION_CODE[m] for m in ("", "hold", "line", "circle", "waypoints", "stream")} == {
        "": 0, "hold": 1, "line": 2, "circle": 3, "waypoints": 4, "stream": 5}
    r = Record(logrec.REF_LOG)
    for name, code in logrec.MOTION_CODE.items():
        r["motion"][0] = code
        _, d = logrec.decode(logrec.TOPIC_ID["/reference/left"], logrec.BIN, r.bytes())
        assert d["motion"] == name
    r["motion"][0] = len(logrec.MOTIONS)  # a code from a newer kpid
    assert logrec.decode(logrec.TOPIC_ID["/reference/left"], logrec.BIN, r.bytes())[1]["motion"] == ""


def test_binary_log_records_decode_into_the_lockstep_record_shapes():
    """A LowState record and a reference record with its contract-id tail come out of the logger's
    decoder as the dicts the lockstep runtime logs; JSON records pass through as bytes."""
    from kpid.backend.lowlevel import LowState
    from kpid.daemon.convert import rec_to_state, state_to_rec

    s = LowState(tick=7, t_ns=123)
    s.q[:] = np.arange(29) * 0.01
    s.imu_quat_wxyz[:] = (0.0, 1.0, 0.0, 0.0)
    s.motor_fault[3] = True
    s.motor_status_bits[3] = 0x200
    s.temperature_c[:] = 30.0 + np.arange(29) * 0.123456
    s.temperature_c[4] = np.nan  # unknown
    rec = Record(L.LOWSTATE)
    state_to_rec(s, rec)
    topic, d = logrec.decode(logrec.TOPIC_ID["/lowstate"], logrec.BIN, rec.bytes())
    assert topic == "/lowstate" and d["tick"] == 7 and d["q"][5] == pytest.approx(0.05)
    assert d["imu"]["quat_wxyz"] == [0.0, 1.0, 0.0, 0.0] and d["motor_fault"][3] is True
    assert d["motor_status_bits"][3] == 0x200 and d["motor_status_bits"][2] == 0
    assert d["temperature_c"][4] is None and d["temperature_c"][28] == round(30.0 + 28 * 0.123456, 2)
    back = LowState()
    rec_to_state(rec, back)
    assert back.to_bytes() == s.to_bytes()
    r = Record(logrec.REF_LOG)
    r["hand"][0] = 1
    r["motion"][0] = logrec.MOTION_CODE["circle"]
    r["pos"][:] = (0.3, -0.2, 0.1)
    _, d = logrec.decode(logrec.TOPIC_ID["/reference/right"], logrec.BIN, r.bytes() + b"winch-1")
    assert d["hand"] == "right" and d["motion"] == "circle" and d["contract_id"] == "winch-1" and d["pos_m"][0] == 0.3
    assert logrec.decode(logrec.TOPIC_ID["/events"], logrec.JSON, b'{"kind":"x"}') == ("/events", b'{"kind":"x"}')
    with pytest.raises(ValueError):
        logrec.decode(logrec.TOPIC_ID["/lowcmd"], logrec.BIN, b"\0" * 16)


@pytest.fixture(scope="module")
def kernel_in_hold():
    from kpid.backend.lowlevel import LowCmd
    from kpid.backend.mujoco_backend import MujocoBackend
    from kpid.config import load_config
    from kpid.robot_model import RobotModel
    from kpid.runtime.kernel import ArmKernel
    from kpid.wire import decode_contract

    cfg = load_config()
    rm = RobotModel.from_config(cfg)
    be = MujocoBackend(cfg.model_path(), cfg.sim, palms=dict(cfg.model.palms))
    be.reset()
    k, cmd = ArmKernel(cfg, rm), LowCmd()
    k.submit(decode_contract((REPO / "schemas" / "examples" / "winch_contract.json").read_bytes()))
    for i in range(1, 60):
        be.advance(i * 2_000_000)
        k.control_tick(be.read_state(), i * 0.002, cmd)
        be.write_command(cmd, i * 2_000_000)
    return k


def test_motion_snapshot_survives_the_snapshot_slot_record(kernel_in_hold):
    """pack -> record bytes -> unpack gives the same MotionSnapshot numbers, and the adaptation run on
    the unpacked copy gives the same θ as on the original."""
    import copy

    from kpid.daemon.snapshot import equal, pack, unpack

    k = kernel_in_hold
    snap = k.motion_snapshot()
    rec = Record(L.SNAPSHOT)
    pack(snap, rec, 5, 3)
    copy_rec = Record(L.SNAPSHOT, np.frombuffer(rec.bytes(), dtype=np.uint8).copy())
    back = unpack(copy_rec, snap.contract_id)
    assert copy_rec.get_int("applied_seq") == 3 and equal(snap, back)
    k2 = copy.deepcopy(k)
    w = {h: np.zeros(6) for h in ("left", "right")}
    a, b = k.adapt(snap, w), k2.adapt(back, {h: v.copy() for h, v in w.items()})
    assert np.array_equal(a.theta["right"].stiffness, b.theta["right"].stiffness)


def test_published_state_matches_the_interaction_state_schema(kernel_in_hold):
    """An InteractionState built from kstate/theta/wrench records validates against
    schemas/interaction_state.schema.json and names the contract's specs."""
    jsonschema = pytest.importorskip("jsonschema")
    from kpid.daemon.views import interaction_state
    from kpid.wire import decode_contract, encode

    c = decode_contract((REPO / "schemas" / "examples" / "winch_contract.json").read_bytes())
    kst, th, wr = Record(L.KSTATE), Record(L.THETA), Record(L.WRENCH)
    kst["t_ns"][0], kst["applied_seq"][0], th["seq"][0], th["n_specs"][0] = 10, 2, 2, len(c.specs)
    for h in ("left", "right"):
        kst[f"{h}.K"][:] = np.eye(6).reshape(-1) * 300
        kst[f"{h}.nominal_quat"][0] = kst[f"{h}.ref_quat"][0] = kst[f"{h}.palm_quat"][0] = 1.0
    th["status"][0] = L.ADAPT_STATUS.index("optimal")
    th["specs"][3] = np.nan  # a non-finite force is published as 0, never as NaN
    msg = interaction_state(kst, th, wr, "active", c, 1, "daqp")
    doc = json.loads(encode(msg))
    schema = json.loads((REPO / "schemas" / "interaction_state.schema.json").read_text())
    jsonschema.validate(doc, schema)
    assert [s["name"] for s in doc["specs"]][:2] == ["crank_tangent", "crank_radial_axial"]
    assert doc["hands"]["left"]["stiffness_diag"] == [300.0] * 6 and doc["specs"][0]["force_measured"] == 0.0
    assert doc["adaptation"]["method"] == "qp" and doc["adaptation"]["solver"] == "daqp"


def test_published_state_and_status_carry_the_arm_motor_temperatures(kernel_in_hold):
    """Per hand the 7 arm motor temperatures (G1 order) and the hottest; in Status the three hottest
    motors, the hottest arm motor and the warning level; `kpid status` prints the hottest arm motor."""
    jsonschema = pytest.importorskip("jsonschema")
    from kpid.commands.status import format_status
    from kpid.config import load_config
    from kpid.daemon.views import RateMeter, interaction_state, status
    from kpid.wire import Status, decode, encode

    kst, th, wr = Record(L.KSTATE), Record(L.THETA), Record(L.WRENCH)
    for h in ("left", "right"):
        kst[f"{h}.nominal_quat"][0] = kst[f"{h}.ref_quat"][0] = kst[f"{h}.palm_quat"][0] = 1.0
    temps = np.full(29, 30.0)
    temps[25] = 71.234  # right elbow
    temps[3] = 80.0  # left knee: hotter, but not an arm motor
    temps[20] = np.nan  # left wrist pitch unknown
    doc = json.loads(encode(interaction_state(kst, th, wr, "hold", None, 1, temperatures=temps)))
    jsonschema.validate(doc, json.loads((REPO / "schemas" / "interaction_state.schema.json").read_text()))
    right, left = doc["hands"]["right"], doc["hands"]["left"]
    assert right["motor_temperatures_c"] == [30.0, 30.0, 30.0, 71.23, 30.0, 30.0, 30.0]
    assert right["hottest_motor"] == {"motor": "right_elbow", "index": 25, "temperature_c": 71.23}
    assert left["motor_temperatures_c"] == [] and left["hottest_motor"]["index"] == 15  # one unknown: no list
    none = json.loads(encode(interaction_state(kst, th, wr, "hold", None, 2)))
    assert none["hands"]["left"]["motor_temperatures_c"] == [] and none["hands"]["left"]["hottest_motor"] is None

    cfg = load_config()
    sh = type("Sh", (), {"timing": {n: np.zeros(L.timing.BLOCK_WORDS, dtype=np.int64) for n in L.TIMED}})()
    st = status(cfg, sh, "hold", None, RateMeter(), 0, "builtin:g1", None, {}, {}, temps)
    d = json.loads(encode(st))
    jsonschema.validate(d, json.loads((REPO / "schemas" / "status.schema.json").read_text()))
    assert [m["index"] for m in d["hottest_motors"]] == [3, 25, 0]
    assert d["hottest_arm_motor"]["motor"] == "right_elbow" and d["motor_temp_warn_c"] == 90.0
    text = format_status(decode(encode(st), Status))
    line = next(ln for ln in text.splitlines() if ln.startswith("arm temp"))
    assert "right_elbow (25) 71.2 °C (warning at 90 °C)" in line and "left_knee 80.0 °C" in line
    temps[25] = 93.0
    st = status(cfg, sh, "hold", None, RateMeter(), 0, "builtin:g1", None, {}, {}, temps)
    assert "WARNING: at or above 90 °C" in format_status(st)
    st = status(cfg, sh, "hold", None, RateMeter(), 0, "builtin:g1", None, {}, {}, None)
    assert st.hottest_motors == [] and st.hottest_arm_motor is None
    assert next(ln for ln in format_status(st).splitlines() if ln.startswith("arm temp")).split()[-1] == "-"


def test_status_carries_the_stream_counts():
    """The impedance process's streamed-target counts (its imp_info ``streams``) reach the Status,
    valid against its schema, and `kpid status` prints them."""
    jsonschema = pytest.importorskip("jsonschema")
    from kpid.commands.status import format_status
    from kpid.config import load_config
    from kpid.daemon.views import RateMeter, status
    from kpid.wire import Status, decode, encode

    cfg = load_config()
    sh = type("Sh", (), {"timing": {n: np.zeros(L.timing.BLOCK_WORDS, dtype=np.int64) for n in L.TIMED}})()
    counts = {"right": {"accepted": 10, "out_of_order": 2, "stale": 3, "future": 1, "limited": 4},
              "left": {"accepted": 0, "out_of_order": 0, "stale": 0, "future": 0, "limited": 0}}
    st = status(cfg, sh, "active", "teleop", RateMeter(), 0, "builtin:g1", None, {}, {}, None,
                streams=counts, references_invalid=5)
    d = json.loads(encode(st))
    jsonschema.validate(d, json.loads((REPO / "schemas" / "status.schema.json").read_text()))
    assert d["streams"]["right"] == counts["right"] and d["references_invalid"] == 5
    line = next(ln for ln in format_status(decode(encode(st), Status)).splitlines() if ln.startswith("streams"))
    assert "right 10 accepted, dropped 2 out of order / 3 stale / 1 future, 4 step-limited" in line and "5 invalid" in line


def test_realtime_setup_reports_what_it_could_not_do():
    """Pinning to CPUs that do not exist is reported as a warning, not an error."""
    import msgspec

    from kpid.config import CpuConfig
    from kpid.daemon.rt import setup_process

    before = os.sched_getaffinity(0)
    try:
        w = setup_process("gateway", msgspec.structs.replace(CpuConfig(), gateway=[1023], realtime=False))
        assert any("cpu.gateway" in x for x in w)
    finally:
        os.sched_setaffinity(0, before)


def test_listen_endpoints_and_validator_fallback():
    """The banner reads listen endpoints (not comments) from the shipped Zenoh config; a validator
    failure still gives a rejection naming the field msgspec points at."""
    from kpid.daemon.gateway_proc import fallback_errors
    from kpid.daemon.supervisor import listen_endpoints

    assert listen_endpoints(REPO / "configs" / "zenoh.json5") == ["tcp/127.0.0.1:7447"]
    doc = json.loads((REPO / "schemas" / "examples" / "box_contract.json").read_text())
    doc["specs"][1]["direction"]["kind"] = [1]
    errs = fallback_errors(json.dumps(doc).encode(), TypeError("unhashable"))
    assert errs[0].path == "specs[1].direction.kind"
    assert fallback_errors(b"{oops", TypeError("x"))[0].path == "$"


def test_run_refuses_the_viewer_without_a_display_and_a_bad_duration():
    """``kpid run --viewer`` without DISPLAY exits 2 with a reason (nothing is started)."""
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    r = subprocess.run([sys.executable, "-m", "kpid", "run", "--viewer"], env=env, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2 and "display" in r.stderr
    r = subprocess.run([sys.executable, "-m", "kpid", "run", "--duration", "-1"], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2 and "--duration" in r.stderr


class _FakeSlot:
    def __init__(self, **ints):
        self.ints = dict(ints)
        self.local = self
        self.written: list[bytes] = []

    def read(self):
        return None

    def get_int(self, name):
        return self.ints.get(name, 0)

    def write(self, data):
        self.written.append(data)


class _FakeDemoTask:
    def __init__(self, n_revisions: int):
        self.left = n_revisions
        self.revised_at: list[float] = []

    def contract(self, be):  # noqa: ARG002
        return "first"

    def revise(self, be, t_s):  # noqa: ARG002
        if self.left == 0:
            return None
        self.left -= 1
        self.revised_at.append(t_s)
        return f"revision-{len(self.revised_at)}"


def test_demo_stages_publish_the_contract_then_a_revision_after_each_completed_stage(monkeypatch):
    """The daemon's demo runs the lockstep's StageLoop: the first contract once held and calibrated
    for SETTLE_S; after the stage runs (active) and ends (hold again) and REVISE_AFTER_S passes,
    the task's revision; no more once the task has none; a fault ends the demo."""
    from types import SimpleNamespace

    from kpid.daemon import backend_proc as B
    from kpid.sim.stages import SETTLE_S, StageLoop
    from kpid.sim.tasks.base import REVISE_AFTER_S

    monkeypatch.setattr("kpid.wire.encode", lambda c: c.encode())
    imp, wrench, demo_slot = _FakeSlot(mode=L.MODE_CODE["hold"]), _FakeSlot(calibrated=1), _FakeSlot()
    me = SimpleNamespace(sh=SimpleNamespace(imp=imp, wrench=wrench, demo=demo_slot))
    me._publish = lambda c: B.BackendChild._publish(me, c)
    task = _FakeDemoTask(1)
    st = StageLoop(task)

    def at(t_s, mode=None):
        if mode is not None:
            imp.ints["mode"] = L.MODE_CODE[mode]
        B.BackendChild._demo_step(me, st, None, t_s)

    at(0.0)
    at(0.5)
    assert demo_slot.written == []  # not yet held for SETTLE_S
    at(0.0 + SETTLE_S + 0.01)
    assert demo_slot.written == [b"first"] and st.phase == "sent"
    at(1.2, "active")
    at(5.0, "hold")  # the stage's motion ended
    at(5.0 + 0.5 * REVISE_AFTER_S)
    assert demo_slot.written == [b"first"]
    at(5.0 + REVISE_AFTER_S + 0.01)
    assert demo_slot.written == [b"first", b"revision-1"] and task.revised_at
    at(6.0, "active")
    at(9.0, "hold")
    at(10.0)
    assert st.done and len(demo_slot.written) == 2 and st.stages == 2  # the task had no further stage
    st2 = StageLoop(_FakeDemoTask(1))
    imp.ints["mode"] = L.MODE_CODE["fault"]
    B.BackendChild._demo_step(me, st2, None, 0.0)
    assert st2.done and st2.why_done == "fault" and len(demo_slot.written) == 2


def test_stage_loop_waits_for_calibration_and_gives_up_on_a_stage_that_never_runs():
    """The first stage needs the estimate calibrated as well as SETTLE_S of hold; a stage that is
    sent but never becomes active within APPLY_TIMEOUT_S (refused) ends the loop."""
    from kpid.kernel.safety import Mode
    from kpid.sim.stages import APPLY_TIMEOUT_S, SETTLE_S, StageLoop

    st = StageLoop(_FakeDemoTask(3))
    assert st.step(0.0, Mode.HOLD, False, None) is None
    assert st.step(SETTLE_S + 0.5, Mode.HOLD, False, None) is None  # held long enough, not calibrated
    assert st.step(SETTLE_S + 0.6, Mode.HOLD, True, None) == "first"
    assert st.step(SETTLE_S + 0.6 + APPLY_TIMEOUT_S / 2, Mode.HOLD, True, None) is None and not st.done
    st.step(SETTLE_S + 0.7 + APPLY_TIMEOUT_S, Mode.HOLD, True, None)
    assert st.done and "not applied" in st.why_done
    st = StageLoop(_FakeDemoTask(3))
    assert st.step(0.0, Mode.IDLE, True, None) is None and st.step(SETTLE_S + 1, Mode.IDLE, True, None) is None
    assert st.phase == "wait"  # idle never counts as holding


def test_demo_params_go_from_the_supervisor_through_the_pickled_child_spec_into_the_backends_task():
    """``kpid run --demo winch --param ...``: the supervisor puts the overrides into every ChildSpec
    (pickled to the child) and the backend's demo instance is drawn with them."""
    import io
    import pickle
    from types import SimpleNamespace

    from kpid.config import load_config
    from kpid.daemon import backend_proc as B
    from kpid.daemon.proc import ChildSpec
    from kpid.daemon.supervisor import Supervisor
    from kpid.sim.tasks import get_task

    cfg = load_config()
    params = {"load_mass_kg": "31.5", "centre_error_m": "0.06:0.08"}
    sup = Supervisor(cfg, config_path=None, overrides={}, demo="winch", demo_seed=3, demo_params=params, quiet=True,
                     out=io.StringIO())  # not the default sys.stderr bound at import (pytest may have closed it)
    spec = pickle.loads(pickle.dumps(ChildSpec(name="backend", shm_name="unused", **sup.base_spec)))
    assert spec.demo_params == params and ChildSpec(name="x", shm_name="y", config_path=None).demo_params == {}
    be, inst, viewer, _t0 = B.BackendChild._open_mujoco(SimpleNamespace(cfg=cfg, spec=spec))
    assert viewer is None and inst.params["load_mass_kg"] == 31.5 and 0.06 <= inst.params["centre_error_m"] <= 0.08
    drawn = get_task("winch").instance(3).params
    assert inst.params["handle_radius_m"] == drawn["handle_radius_m"] and inst.params["seed"] == 3
    assert be.mj_model.body("winch_load").mass[0] == pytest.approx(31.5)  # set up with the fixed mass


def test_a_child_notices_its_supervisors_death_at_once():
    """supervisor_gone(): false while the supervisor (here a stand-in process) lives, true within a
    tick of its SIGKILL (its pidfd; the parent-pid check covers a re-parented child)."""
    import signal

    from kpid.daemon.proc import Child, ChildSpec

    sup = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        c = Child.__new__(Child)
        c.supervisor_died = False
        c._watch_supervisor(ChildSpec("impedance", "none", None, metadata={"kpid_pid": str(sup.pid)}))
        assert not c.supervisor_gone()
        os.kill(sup.pid, signal.SIGKILL)
        sup.wait(5)
        t0 = time.monotonic()
        while not c.supervisor_gone() and time.monotonic() - t0 < 1.0:
            time.sleep(0.001)
        assert c.supervisor_gone() and c.supervisor_died
        assert time.monotonic() - t0 < 0.05
    finally:
        if sup.poll() is None:
            sup.kill()
            sup.wait(5)
    c = Child.__new__(Child)
    c.supervisor_died = False
    c._watch_supervisor(ChildSpec("impedance", "none", None))  # no supervisor pid: the parent-pid check only
    assert not c.supervisor_gone()
    c._ppid0 = -1  # re-parented
    assert c.supervisor_gone()


def test_parent_death_signal_reaches_a_grandchild_when_its_parent_is_killed(tmp_path):
    """set_parent_death_signal(SIGTERM) in a child of a process that is then SIGKILLed: the child
    gets SIGTERM (it writes a marker file from its handler) within a few milliseconds."""
    import signal

    marker = tmp_path / "got_term"
    child_code = (
        "import signal, sys, time, pathlib\n"
        f"sys.path.insert(0, {str(REPO)!r})\n"
        "from kpid.daemon.entry import set_parent_death_signal\n"
        f"m = pathlib.Path({str(marker)!r})\n"
        "signal.signal(signal.SIGTERM, lambda *_: (m.write_text(str(time.monotonic())), sys.exit(0)))\n"
        "assert set_parent_death_signal(signal.SIGTERM)\n"
        "pathlib.Path(str(m) + '.ready').write_text('1')\n"
        "time.sleep(30)\n"
    )
    parent_code = f"import subprocess, sys, time\nsubprocess.Popen([sys.executable, '-c', {child_code!r}])\ntime.sleep(60)\n"
    parent = subprocess.Popen([sys.executable, "-c", parent_code])
    try:
        t_end = time.monotonic() + 20
        while not Path(str(marker) + ".ready").exists():
            assert time.monotonic() < t_end, "the child never started"
            time.sleep(0.01)
        t_kill = time.monotonic()
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait(5)
        while not marker.exists():
            assert time.monotonic() - t_kill < 5, "no SIGTERM reached the child"
            time.sleep(0.001)
        time.sleep(0.05)
        assert float(marker.read_text()) - t_kill < 0.5  # a few ms normally; generous for a loaded host
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait(5)
