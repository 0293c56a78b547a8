"""The daemon's shared memory: every slot, ring and table, and who writes it.

=================  ===========  ==========================================  ==================
region             writer       content                                     readers
=================  ===========  ==========================================  ==================
``ctl``            supervisor   epoch, shutdown phase, faults it detected,  all
                                mode commands, damping override
``lowstate``       backend      latest LowState (500 Hz)                    impedance, estimator
``lowcmd``         impedance    latest LowCmd (500 Hz)                      backend
``backend``        backend      backend status (override applied, ...)      supervisor
``imp``            impedance    mode, applied contract, per tick            all
``imp_info``       impedance    JSON: mode, fault reason, contract id       supervisor, gateway
``kstate``         impedance    palm/reference/θ in use (100 Hz)            gateway
``snapshot``       impedance    MotionSnapshot, flattened (100 Hz)          adaptation
``wrench``         estimator    palm wrench estimates (200 Hz), bias        impedance, gateway
``theta``          adaptation   θ per hand + per-spec report (100 Hz)       impedance, gateway
``ref_left/right`` gateway      newest streamed palm target per hand        impedance
``contract``       gateway      newest accepted contract (seq, JSON) and    impedance, adaptation
                                its compiled plan (msgpack)
``mode_req``       gateway      JSON mode command request                   supervisor
``mode_rep``       supervisor   JSON reply to it                            gateway
``task``           backend      JSON demo-task status (10 Hz)               supervisor, gateway
``backend_info``   backend      JSON backend details for status (10 Hz)     gateway
``demo``           backend      the demo task's contract (JSON)             gateway
``loginfo``        logger       JSON: current file, records, drops          supervisor, gateway
``sup_info``       supervisor   JSON: why it faulted each process           impedance
``zenoh_shm``      gateway      JSON: the Zenoh shm files it holds (1 Hz)   the next start
``beats``          each proc    heartbeat row per process                   supervisor, gateway
``note_<proc>``    that proc    JSON: start-up warnings (real-time setup)   supervisor
``timing_<loop>``  that loop    :mod:`kpid.daemon.timing` block             gateway, logger
``log_<proc>``     that proc    ring of log records                         logger
``ev_<proc>``      that proc    ring of Event JSON                          gateway
=================  ===========  ==========================================  ==================
"""

from __future__ import annotations

import numpy as np

from kpid.backend.lowlevel import N_MOTORS
from kpid.daemon import timing
from kpid.daemon.ring import Ring
from kpid.daemon.seqlock import Layout, RecordSlot, SeqlockSlot
from kpid.daemon.shm import Arena
from kpid.wire import MODE_COMMANDS, MODES
from kpid.wire import limits as WL

N = N_MOTORS
MAX_SPECS = WL.MAX_SPECS

PROCS: tuple[str, ...] = ("supervisor", "backend", "impedance", "estimator", "adaptation", "gateway", "logger")
LOOPS: tuple[str, ...] = ("backend", "impedance", "estimator", "adaptation")
"""Processes whose death or silence is a fault (the arms go to damping)."""
TIMED: tuple[str, ...] = ("backend", "impedance", "estimator", "adaptation", "gateway", "logger")
LOG_PRODUCERS: tuple[str, ...] = ("supervisor", "backend", "impedance", "estimator", "adaptation", "gateway")
EVENT_PRODUCERS: tuple[str, ...] = ("supervisor", "backend", "impedance", "adaptation")

MODE_CODE = {m: i for i, m in enumerate(MODES)}  # idle 0, hold 1, active 2, fault 3
CMD_CODE = {c: i + 1 for i, c in enumerate(MODE_COMMANDS)}  # enable 1, hold 2, stop 3, reset 4
CMD_NAME = {v: k for k, v in CMD_CODE.items()}
FRAME_CODE = {"world": 0, "pelvis": 1, "torso": 2}
FRAME_NAME = {v: k for k, v in FRAME_CODE.items()}

# shutdown phases (ctl.shutdown)
RUN, DAMP, STOP, FINAL = 0, 1, 2, 3  # FINAL: the logger drains what is left and closes

# heartbeat row words
BEAT_COUNT, BEAT_NS, BEAT_PID, BEAT_STARTED_NS, BEAT_READY, BEAT_RT_OK = range(6)
BEAT_WORDS = 8

# -- record layouts --------------------------------------------------------------------------

CTL = Layout([
    ("epoch_ns", 1, "i"), ("shutdown", 1, "i"), ("fault_seq", 1, "i"), ("fault_code", 1, "i"),
    ("fault_proc", 1, "i"), ("fault_noticed_ns", 1, "i"), ("fault_active", 1, "i"), ("damp_override", 1, "i"),
    ("mode_cmd_seq", 1, "i"), ("mode_cmd", 1, "i"), ("auto_enable", 1, "i"), ("override_since_ns", 1, "i"),
    ("ready", 1, "i"), ("logging", 1, "i"),
    # every process the supervisor has faulted since the last reset (bit PROCS.index(name)), and each one's
    # Fault code: one fault event per process, however many fail at once
    ("fault_mask", 1, "i"), ("fault_codes", 8, "i"),
])

LOWSTATE = Layout([
    ("tick", 1, "i"), ("t_ns", 1, "i"), ("mode_machine", 1, "i"),
    ("q", N, "f"), ("dq", N, "f"), ("ddq", N, "f"), ("tau_est", N, "f"),
    ("motor_mode", N, "f"), ("motor_fault", N, "f"),
    ("imu_quat_wxyz", 4, "f"), ("imu_gyro_rad_s", 3, "f"), ("imu_accel_m_s2", 3, "f"),
    ("temperature_c", N, "f"), ("motor_status_bits", N, "i"),
    ("casing_temperature_c", N, "f"), ("seq", 1, "i"),
])

LOWCMD = Layout([
    ("seq", 1, "i"), ("t_ns", 1, "i"), ("mode_machine", 1, "i"), ("mode_pr", 1, "i"), ("damping", 1, "i"),
    ("daemon_mode", 1, "i"),
    ("mode", N, "f"), ("q", N, "f"), ("dq", N, "f"), ("tau", N, "f"), ("kp", N, "f"), ("kd", N, "f"),
])

BACKEND = Layout([
    ("t_ns", 1, "i"), ("sim_t_ns", 1, "i"), ("override_applied_ns", 1, "i"), ("cmd_seq_applied", 1, "i"),
    ("own_damping", 1, "i"), ("cmds_applied", 1, "i"), ("damping_applied_ns", 1, "i"),
    # the simulator's clock (the simulation's now, on the monotonic clock's scale: equal to it when the
    # simulator keeps real time; 0 on the real robot), the loop it is holding its physics for (1 + index in
    # kpid.daemon.simclock.WAITED_LOOPS, 0 = none) and the wall-clock time it has held its physics in all
    ("sim_clock_ns", 1, "i"), ("holding_for", 1, "i"), ("held_ns", 1, "i"),
])

IMP = Layout([
    ("tick", 1, "i"), ("t_ns", 1, "i"), ("mode", 1, "i"), ("mode_seq", 1, "i"), ("applied_seq", 1, "i"),
    ("fault_seq_seen", 1, "i"), ("mode_cmd_done", 1, "i"), ("fault_code", 1, "i"), ("damping_since_ns", 1, "i"),
    ("hold_since_ns", 1, "i"), ("calibrate", 1, "i"), ("stalls", 1, "i"),
])

HAND_STATE_FIELDS = [
    ("active", 1, "f"), ("nominal_pos", 3, "f"), ("nominal_quat", 4, "f"), ("ref_pos", 3, "f"), ("ref_quat", 4, "f"),
    ("palm_pos", 3, "f"), ("palm_quat", 4, "f"), ("twist", 6, "f"), ("K", 36, "f"), ("D", 36, "f"), ("rho", 1, "f"),
    ("ff", 6, "f"), ("lead", 1, "f"), ("gate", 1, "f"), ("done", 1, "f"), ("stale", 1, "f"), ("phase", 1, "f"),
    ("progress", 1, "f"), ("confidence", 1, "f"), ("limit", 7, "f"),
    # where a contract applied now would start (kpid.daemon.anchor: the gateway compiles from it)
    ("start_pos", 3, "f"), ("start_rot", 9, "f"),
]
KSTATE = Layout(
    [("t_ns", 1, "i"), ("applied_seq", 1, "i"), ("mode", 1, "i"), ("phase", 1, "f"), ("progress", 1, "f"),
     # the frames a contract may name, (R, p) into the kernel world (kpid.daemon.anchor)
     ("pelvis_rot", 9, "f"), ("torso_rot", 9, "f"), ("torso_pos", 3, "f"), ("has_torso", 1, "i")]
    + [(f"{h}.{n}", k, t) for h in ("left", "right") for n, k, t in HAND_STATE_FIELDS]
)

_HAND_SNAP = [
    ("palm_rot", 9, "f"), ("tangent", 3, "f"), ("normal_hint", 3, "f"), ("e_cond", 6, "f"), ("e_nom_h", 6, "f"),
    ("e_cond_h", 6, "f"), ("dr_drho_h", 6, "f"), ("twist", 6, "f"), ("wrench_est", 6, "f"), ("m_tangent", 3, "f"),
    ("has_tangent", 1, "i"), ("has_normal", 1, "i"), ("has_m_tangent", 1, "i"),
    ("confidence", 1, "f"), ("trusted", 1, "i"), ("limit", 7, "f"),
]
SNAPSHOT = Layout(
    [("t_ns", 1, "i"), ("applied_seq", 1, "i"), ("has_motion", 1, "i"), ("has_torso", 1, "i"),
     ("pelvis_rot", 9, "f"), ("torso_rot", 9, "f")]
    + [(f"{h}.{n}", k, t) for h in ("left", "right") for n, k, t in _HAND_SNAP]
)

WRENCH = Layout([
    ("t_ns", 1, "i"), ("tick", 1, "i"), ("calibrated", 1, "i"), ("calibrating", 1, "i"),
    ("left", 6, "f"), ("right", 6, "f"), ("bias_left", 7, "f"), ("bias_right", 7, "f"),
    ("confidence_left", 1, "f"), ("confidence_right", 1, "f"),
])

SPEC_WORDS = 9  # dir (3), force measured, predicted, band held, unattainable, stiffness, reason code
SPEC_REASONS = ("", "joint limit", "wrench estimate not trusted")  # reason code -> the state's `reason`
THETA = Layout(
    [("t_ns", 1, "i"), ("seq", 1, "i"), ("status", 1, "i"), ("closed_form", 1, "i"), ("n_specs", 1, "i"),
     ("iterations", 1, "i"), ("solve_us", 1, "f"), ("step_us", 1, "f")]
    + [(f"{h}.{n}", k, "f") for h in ("left", "right") for n, k in (("K", 36), ("D", 36), ("rho", 1), ("ff", 6))]
    + [("specs", MAX_SPECS * SPEC_WORDS, "f")]
)
ADAPT_STATUS = ("none", "closed_form", "optimal", "solver_failed", "disabled", "input_invalid", "no_contract")

REF = Layout([
    ("count", 1, "i"), ("arrival_ns", 1, "i"), ("sender_t_ns", 1, "i"), ("seq", 1, "i"), ("frame", 1, "i"),
    ("pos", 3, "f"), ("quat", 4, "f"),
])

CONTRACT_HDR = 24  # [i64 contract seq][i64 accepted_ns][i64 JSON bytes] then the JSON, then the plan
#: Most bytes of a compiled plan (kpid.kernel.plan_codec): two 256-waypoint cores with their 4,096-point
#: grids take ~370 kB; the gateway rejects a contract whose plan would not fit.
PLAN_MAX_BYTES = 1 << 19

JSON_SMALL = 8192
CONTRACT_BYTES = WL.MAX_MESSAGE_BYTES + PLAN_MAX_BYTES + 64
DEMO_BYTES = 1 << 18

RING_BYTES = {
    "log_supervisor": 1 << 18, "log_backend": 1 << 22, "log_impedance": 1 << 22, "log_estimator": 1 << 20,
    "log_adaptation": 1 << 21, "log_gateway": (1 << 22) + (1 << 21),
    "ev_supervisor": 1 << 18, "ev_backend": 1 << 16, "ev_impedance": 1 << 18, "ev_adaptation": 1 << 18,
}


def regions() -> dict[str, int]:
    """The region table every process builds its Arena from (same order, same sizes)."""
    r = {
        "ctl": RecordSlot.size_for(CTL),
        "lowstate": RecordSlot.size_for(LOWSTATE),
        "lowcmd": RecordSlot.size_for(LOWCMD),
        "backend": RecordSlot.size_for(BACKEND),
        "imp": RecordSlot.size_for(IMP),
        "imp_info": SeqlockSlot.size_for(JSON_SMALL),
        "kstate": RecordSlot.size_for(KSTATE),
        "snapshot": RecordSlot.size_for(SNAPSHOT),
        "wrench": RecordSlot.size_for(WRENCH),
        "theta": RecordSlot.size_for(THETA),
        "ref_left": RecordSlot.size_for(REF),
        "ref_right": RecordSlot.size_for(REF),
        "contract": SeqlockSlot.size_for(CONTRACT_BYTES),
        "mode_req": SeqlockSlot.size_for(JSON_SMALL),
        "mode_rep": SeqlockSlot.size_for(JSON_SMALL),
        "task": SeqlockSlot.size_for(JSON_SMALL),
        "backend_info": SeqlockSlot.size_for(JSON_SMALL),
        "demo": SeqlockSlot.size_for(DEMO_BYTES),
        "loginfo": SeqlockSlot.size_for(JSON_SMALL),
        "sup_info": SeqlockSlot.size_for(JSON_SMALL),
        "zenoh_shm": SeqlockSlot.size_for(JSON_SMALL),
        "beats": 8 * BEAT_WORDS * len(PROCS),
    }
    for name in PROCS:
        r[f"note_{name}"] = SeqlockSlot.size_for(JSON_SMALL)
    for name in TIMED:
        r[f"timing_{name}"] = timing.BLOCK_BYTES
    for name, n in RING_BYTES.items():
        r[name] = Ring.size_for(n)
    return r


class Shared:
    """Typed access to the daemon's arena (each process makes its own; uses what it needs)."""

    def __init__(self, arena: Arena):
        self.arena = arena
        b = arena.buf
        self.ctl = RecordSlot(b("ctl"), CTL)
        self.lowstate = RecordSlot(b("lowstate"), LOWSTATE)
        self.lowcmd = RecordSlot(b("lowcmd"), LOWCMD)
        self.backend = RecordSlot(b("backend"), BACKEND)
        self.imp = RecordSlot(b("imp"), IMP)
        self.imp_info = SeqlockSlot(b("imp_info"))
        self.kstate = RecordSlot(b("kstate"), KSTATE)
        self.snapshot = RecordSlot(b("snapshot"), SNAPSHOT)
        self.wrench = RecordSlot(b("wrench"), WRENCH)
        self.theta = RecordSlot(b("theta"), THETA)
        self.ref = {"left": RecordSlot(b("ref_left"), REF), "right": RecordSlot(b("ref_right"), REF)}
        self.contract = SeqlockSlot(b("contract"))
        self.mode_req = SeqlockSlot(b("mode_req"))
        self.mode_rep = SeqlockSlot(b("mode_rep"))
        self.task = SeqlockSlot(b("task"))
        self.backend_info = SeqlockSlot(b("backend_info"))
        self.demo = SeqlockSlot(b("demo"))
        self.loginfo = SeqlockSlot(b("loginfo"))
        self.sup_info = SeqlockSlot(b("sup_info"))
        self.zenoh_shm = SeqlockSlot(b("zenoh_shm"))
        self.beats = arena.array("beats", np.int64, (len(PROCS), BEAT_WORDS))
        self.timing = {n: arena.array(f"timing_{n}", np.int64, (timing.BLOCK_WORDS,)) for n in TIMED}
        self.notes = {p: SeqlockSlot(b(f"note_{p}")) for p in PROCS}
        self.log = {p: Ring(b(f"log_{p}")) for p in LOG_PRODUCERS}
        self.events = {p: Ring(b(f"ev_{p}")) for p in EVENT_PRODUCERS}

    def beat_row(self, proc: str) -> np.ndarray:
        return self.beats[PROCS.index(proc)]

    def close(self) -> None:
        self.arena.close()
