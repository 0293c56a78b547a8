"""The impedance process (500 Hz): :class:`~kpid.runtime.guarded.GuardedKernel` between shared memory slots.

The rules (modes, faults, contract progress) are the mode-and-safety machine's
(:mod:`kpid.kernel.safety`), the same object the lockstep simulator runs; this process does the
I/O around it. Per tick: read the newest LowState and wrench estimate, take a newly accepted
contract's plan (compiled by the gateway, :mod:`kpid.daemon.offloop_compile`; this process never
compiles) from the ``contract`` slot and streamed targets from the ``ref_*`` slots, run
:meth:`GuardedKernel.tick`, write the LowCmd (the controller's, or the damping command: kp 0,
dq* 0, kd = ``safety.damping_kd_nms_rad``, tau 0), publish the events (a fault event carries
``damping_ns``: when the damping LowCmd was written), the ``imp`` record, and at 100 Hz the
kernel state and the motion snapshot for the adaptation process.

On the simulated robot the LowState's age is judged on the simulator's clock (the backend's
``sim_clock_ns``: a paused simulator is a slow one, not a lost robot; :mod:`kpid.daemon.simclock`);
on the real G1 on the monotonic clock, as ever.

From the supervisor (``ctl``): a loop process that died or went silent is a fault from any
mode (damping written at once; one ``fault`` event per process in ``ctl.fault_mask``, naming the
supervisor's reason from ``sup_info``; none for the impedance process itself, whose fault the
supervisor reports); mode commands (enable, hold, stop, reset: reset is refused while
a cause persists, e.g. while the supervisor still reports the fault); the shutdown phase (damping
whatever the mode). Any exception in a tick takes the damping path (a ``kernel fault``) instead
of killing the process.

The daemon starts in ``idle``; with auto-enable it holds at the first fresh LowState. A
restarted impedance process inherits the supervisor's fault state.
"""

from __future__ import annotations

import json
import time

import numpy as np

from kpid.backend.lowlevel import LowCmd, LowState
from kpid.daemon import layout as L
from kpid.daemon.anchor import write_anchor
from kpid.daemon.contract_slot import read_plan
from kpid.daemon.convert import cmd_to_rec, rec_to_state
from kpid.daemon.events import EventSink
from kpid.daemon.logrec import BIN, LOWCMD_LOG, MOTION_CODE, REF_LOG, TOPIC_ID
from kpid.daemon.proc import Child
from kpid.daemon.seqlock import Record
from kpid.daemon.simclock import state_age_ns
from kpid.daemon.snapshot import pack
from kpid.kernel.safety import Fault, Mode
from kpid.kernel.so3 import matrix_to_quat_wxyz
from kpid.kernel.types import HANDS

CALIBRATE_AFTER_S = 0.5
#: Fault texts by code, as the supervisor raises them (kept for compatibility; see kpid.kernel.safety.Fault).
FAULT_REASONS = {int(f): f.text for f in Fault}
FAULT_CODE = {v: k for k, v in FAULT_REASONS.items()}


class ImpedanceChild(Child):
    name = "impedance"

    # -- set-up ------------------------------------------------------------------------------
    def setup(self) -> None:
        """Everything before the loop (also used by the in-process tests)."""
        from kpid.robot_model import RobotModel
        from kpid.runtime.guarded import GuardedKernel

        cfg, sh = self.cfg, self.sh
        self.rm = RobotModel.from_config(cfg)
        sh.ctl.read()
        ctl = self.ctl
        restarted_in_fault = bool(ctl.get_int("fault_active"))
        # a restarted impedance process inherits the supervisor's fault state
        self.guard = GuardedKernel(cfg, self.rm, epoch_ns=self.epoch_ns,
                                   mode=Mode.FAULT if restarted_in_fault else Mode.IDLE,
                                   fault_reason="restarted during a fault" if restarted_in_fault else "")
        self.k = self.guard.kernel
        self.state = LowState()
        self.have_state = False
        self.cmd = LowCmd()
        self.guard.damp(self.cmd)
        self.cmdrec = Record(LOWCMD_LOG)
        self.refrec = Record(REF_LOG)
        self.log = sh.log["impedance"]
        self.events = EventSink(sh.events["impedance"], self.log)
        self.imp = sh.imp.layout.record()
        self.kst = sh.kstate.layout.record()
        self.snap = sh.snapshot.layout.record()
        self.fault_seen = ctl.get_int("fault_seq")
        self.fault_mask_seen = ctl.get_int("fault_mask")
        self.sim = cfg.backend == "mujoco"  # the LowState's age on the simulator's clock
        self.faults = 0  # entries into fault (imp_info: the supervisor's end-of-run summary counts them)
        self._info_contract = None
        self._last_mode = Mode.FAULT if restarted_in_fault else Mode.IDLE  # a fault inherited is not a new one
        self.cmd_seen = ctl.get_int("mode_cmd_seq")
        self.cmd_ok, self.cmd_reason = True, None
        self.contract_slot_seen = sh.contract.seq  # contracts accepted before we started are not replayed
        self.mode_seq_seen = -1
        self.damping_since = 0
        self.hold_since = 0
        self.calibrate = 0
        self.calibrate_due = 0.0
        self.cmd_seq = 0
        self.tick = 0
        self.every = cfg.rates.ticks_per_adaptation  # kernel state + snapshot at the adaptation rate
        self.t_damping_written = 0
        self._kv = {h: {n: self.kst[f"{h}.{n}"] for n, _, _ in L.HAND_STATE_FIELDS} for h in HANDS}
        self._refv = {n: self.refrec[n] for n in REF_LOG.fields}
        self._ref_topic = {h: TOPIC_ID[f"/reference/{h}"] for h in HANDS}
        self._ref_tail_id = None
        self._ref_tail = np.zeros(0, dtype=np.uint8)
        self.ref_seen = {h: 0 for h in HANDS}
        #: streamed targets per hand since start: accepted, dropped (out_of_order, stale, future), step-limited
        self.stream_stats = {h: dict.fromkeys(("accepted", "out_of_order", "stale", "future", "limited"), 0) for h in HANDS}
        self._stream_dirty = False
        self._stream_info_ns = 0
        self._write_info()
        self.auto_enable = bool(ctl.get_int("auto_enable"))

    def run(self) -> int:
        self.setup()
        self.realtime()
        period = int(round(1e9 / self.cfg.rates.impedance_hz))

        def on_ctl(now: int, changed: bool) -> None:
            if changed or self.tick == 0:
                self._on_ctl(now)

        for now in self.loop(period, on_ctl=on_ctl):
            self.step(now)
        if self.supervisor_died or self._term:
            self.damp_on_exit(time.monotonic_ns())
        return 0

    def damp_on_exit(self, now: int) -> None:
        """Leaving without the supervisor's ordered shutdown (it died, or SIGTERM): the arms get the
        damping command first, so nothing runs the contract unsupervised."""
        g = self.guard
        g.kernel.drop_pending()
        g.damp(self.cmd, self.state if self.have_state else None)
        self._write_cmd(now, damping=True)

    # -- compatibility views (tests, status) -------------------------------------------------
    @property
    def mode(self) -> str:
        return self.guard.mode.label

    @property
    def fault_reason(self) -> str:
        return self.guard.fault_reason

    @property
    def fault_code(self) -> int:
        f = self.guard.machine.fault
        return int(f) if f is not None and self.guard.mode == Mode.FAULT else 0

    @property
    def applied_seq(self) -> int:
        return self.guard.applied_seq

    @property
    def contract_id(self) -> str | None:
        return self.guard.contract_id

    # -- one tick ----------------------------------------------------------------------------
    def step(self, now: int) -> None:
        try:
            self._step(now)
        except Exception as exc:  # noqa: BLE001 - whatever broke, the arms get damping, not a dead process
            g = self.guard
            g.machine.trip(g.t_of(now), Fault.KERNEL, f"impedance tick error: {type(exc).__name__}: {exc}")
            g.kernel.drop_pending()
            g.damp(self.cmd, self.state if self.have_state else None)
            t_cmd = self._write_cmd(now, damping=True)
            g._collect(now)  # noqa: SLF001 - the machine's events, stamped now
            self._emit(g.drain(damping_ns=t_cmd))
            self._after_mode(now)
            self.tick += 1

    def _step(self, now: int) -> None:
        sh, g = self.sh, self.guard
        t = g.t_of(now)
        if sh.lowstate.read_new():
            rec_to_state(sh.lowstate.local, self.state)
            self.have_state = True
        self._read_wrench()
        if self.auto_enable and g.mode == Mode.IDLE and self.have_state and self.ctl.get_int("shutdown") == L.RUN:
            if not self.ctl.get_int("auto_enable"):
                self.auto_enable = False  # the supervisor withdrew it (gave up waiting)
            elif self._command("enable", now, "start-up (auto enable)")[0]:
                self.auto_enable = False  # once: a later stop stays stopped
        self._take_contract(now)
        if g.mode == Mode.ACTIVE:
            self._theta_in()
            self._stream_in(t, now)
        if self.ctl.get_int("shutdown") >= L.DAMP:
            g.damp(self.cmd, self.state if self.have_state else None)
            controlled = False
        else:
            state = self.state if self.have_state else None
            controlled = g.tick(state, now, self._state_age(now) if self.have_state else None, self.cmd)
        t_cmd = self._write_cmd(now, damping=not controlled)
        if g.events:
            self._emit(g.drain(damping_ns=t_cmd))
        self._after_mode(now)
        if g.mode == Mode.HOLD and self.calibrate_due and t >= self.calibrate_due:
            self.calibrate += 1
            self.calibrate_due = 0.0
        self._publish(now)
        self.tick += 1

    def _state_age(self, now: int) -> int:
        """The newest LowState's age [ns]: on the simulator's clock (simulated robot), else the monotonic one."""
        sim_now = None
        if self.sim:
            b = self.sh.backend
            b.read()
            sim_now = b.local.get_int("sim_clock_ns") or self.state.t_ns  # 0: the simulator has not reported yet
        return state_age_ns(now, self.state.t_ns, sim_now)

    def _emit(self, events) -> None:
        for e in events:
            self.events.emit(e.kind, e.t_ns, e.contract_id, e.reason, e.detail, e.errors)

    def _after_mode(self, now: int) -> None:
        """Book-keeping when the machine changed mode: since-times, calibration, the info slot."""
        m = self.guard.machine
        if m.mode_seq == self.mode_seq_seen:
            if self.contract_id != self._info_contract:  # a contract replaced another: same mode, new id
                self._write_info()
            return
        self.mode_seq_seen = m.mode_seq
        if m.mode == Mode.FAULT and self._last_mode != Mode.FAULT:
            self.faults += 1
        self._last_mode = m.mode
        if m.mode == Mode.HOLD:
            self.hold_since = now
        if m.mode in (Mode.IDLE, Mode.FAULT):
            self.damping_since = self.damping_since or self.t_damping_written or now
        else:
            self.damping_since = 0
        self._write_info()

    # -- inputs ------------------------------------------------------------------------------
    def _read_wrench(self) -> None:
        w = self.sh.wrench
        if w.read_new():
            rec = w.local
            for h in HANDS:
                self.k.wrench[h][:] = rec[h]
                self.k.wrench_confidence[h] = float(rec[f"confidence_{h}"][0]) if rec.get_int("t_ns") else 1.0
            self.guard.wrench_calibrated = bool(rec.get_int("calibrated"))

    def _take_contract(self, now: int) -> None:
        slot = self.sh.contract
        s = slot.seq
        if s == self.contract_slot_seen or s & 1:
            return
        self.contract_slot_seen = s
        got = read_plan(slot)
        if got is None:
            return
        seq, acc_ns, data = got
        # the gateway compiled it (kpid.daemon.offloop_compile): this tick only restores it, a copy
        # bounded by the slot's size, and never compiles (issue 15 §1)
        from kpid.kernel.plan_codec import unpack_plan

        try:
            if not data:
                raise ValueError("no compiled plan in the contract slot (the writer must compile it)")
            plan = unpack_plan(data)
        except Exception as exc:  # noqa: BLE001 - a bad slot must not stop the loop
            self.events.emit("rejected", now, None, f"not applied: {exc}", {"seq": seq})
            return
        if self.ctl.get_int("shutdown") != L.RUN:
            self.events.emit("rejected", now, plan.contract_id, "not applied: daemon is stopping", {"seq": seq})
            return
        self.guard.submit(plan, now, seq, acc_ns)

    def _theta_in(self) -> None:
        """θ from the adaptation process, if it belongs to the contract running now."""
        th = self.sh.theta
        if not th.read_new():
            return
        rec = th.local
        seq = self.guard.applied_seq
        if seq == 0 or rec.get_int("seq") != seq:
            return
        for h in HANDS:
            self.k.set_theta(h, rec[f"{h}.K"], rec[f"{h}.D"], float(rec[f"{h}.rho"][0]), rec[f"{h}.ff"])

    def _stream_in(self, t: float, now: int) -> None:
        k = self.k
        for h in HANDS:
            if not k.is_stream(h):
                continue
            slot = self.sh.ref[h]
            if not slot.read_new():
                continue
            r = slot.local
            cnt = r.get_int("count")
            if cnt == self.ref_seen[h]:
                continue
            self.ref_seen[h] = cnt
            sender = r.get_int("sender_t_ns")
            # t_ns is the sender's reading of this host's monotonic clock (0: unknown -> arrival time);
            # the stream core drops it when older than the motion's staleness or dated in the future
            t_ns = sender if sender > 0 else r.get_int("arrival_ns")
            core = k.refgen[h].core
            limited = core.n_limited
            got = k.push_stream(h, self.t_kernel(t_ns), L.FRAME_NAME.get(r.get_int("frame"), "pelvis"), r["pos"], r["quat"],
                                now=t, seq=r.get_int("seq"))
            st = self.stream_stats[h]
            if got in st:
                st[got] += 1
            st["limited"] += core.n_limited - limited
            self._stream_dirty = True
        if self._stream_dirty and now - self._stream_info_ns >= 100_000_000:  # status counters, at most 10 Hz
            self._write_info()

    # -- ctl: supervisor faults, mode commands, shutdown --------------------------------------
    def _on_ctl(self, now: int) -> None:
        ctl, g = self.ctl, self.guard
        fs = ctl.get_int("fault_seq")
        if fs > self.fault_seen:
            self.fault_seen = fs
            if ctl.get_int("fault_active"):
                self._supervisor_faults(now)
        if not ctl.get_int("fault_mask"):
            self.fault_mask_seen = 0
        if not ctl.get_int("fault_active") and g.machine.external is not None:
            g.clear_external()  # the supervisor restarted what had failed: no longer a cause
        cs = ctl.get_int("mode_cmd_seq")
        if cs > self.cmd_seen:
            self.cmd_seen = cs
            self.cmd_ok, self.cmd_reason = self._command(L.CMD_NAME.get(ctl.get_int("mode_cmd"), "?"), now)
            self._write_info()

    def _supervisor_faults(self, now: int) -> None:
        """The processes the supervisor faulted since we last looked: one fault for each (the first
        trips, the others are ``already_in_fault`` events), damping written at once. A fault of this
        process itself (it was silent) enters fault without events: the supervisor reported it."""
        ctl, g = self.ctl, self.guard
        mask = ctl.get_int("fault_mask")
        if not mask:  # a supervisor that names one process only (tests, an older writer)
            proc = ctl.get_int("fault_proc")
            mask = 1 << proc if 0 <= proc < len(L.PROCS) else 0
            codes = {proc: ctl.get_int("fault_code")}
        else:
            codes = {i: int(ctl["fault_codes"][i]) for i in range(len(L.PROCS))}
        new = mask & ~self.fault_mask_seen
        self.fault_mask_seen |= mask
        if not new:
            return
        why = {}
        _, data = self.sh.sup_info.read_bytes()
        if data:
            try:
                why = dict(json.loads(data).get("faults", {}))
            except (ValueError, AttributeError):
                why = {}
        noticed = ctl.get_int("fault_noticed_ns") or now
        for i, pname in enumerate(L.PROCS):
            if not new & (1 << i):
                continue
            try:
                code = Fault(codes.get(i, 0))
            except ValueError:
                code = Fault.KERNEL
            detail = {"source": "supervisor", "noticed_ns": noticed, "process": pname}
            if why.get(pname):
                detail["why"] = str(why[pname])[:500]
            n = len(g.events)
            g.external_fault(now, code, f"{pname} {code.text}", **detail)
            if pname == self.name:  # reported by the supervisor when it found us silent
                g.events[n:] = [e for e in g.events[n:] if e.kind not in ("fault", "mode_changed")]
        g.damp(self.cmd, self.state if self.have_state else None)
        t_cmd = self._write_cmd(now, damping=True)
        self._emit(g.drain(damping_ns=t_cmd))
        self._after_mode(now)

    def _command(self, cmd: str, now: int, why: str | None = None) -> tuple[bool, str | None]:
        g = self.guard
        before = g.mode
        ok, reason = g.command(cmd, now, why)
        if before in (Mode.IDLE, Mode.FAULT) and g.mode == Mode.HOLD and not self.calibrate:
            self.calibrate_due = g.t_of(now) + CALIBRATE_AFTER_S  # the first hold: calibrate the estimator's bias
        if g.events:
            self._emit(g.drain())
        self._after_mode(now)
        return ok, reason

    def _write_info(self) -> None:
        self._info_contract = self.contract_id
        self.sh.imp_info.write(json.dumps({
            "mode": self.mode, "mode_seq": self.guard.machine.mode_seq, "fault_reason": self.fault_reason or None,
            "contract_id": self.contract_id, "applied_seq": self.applied_seq, "mode_cmd_seq": self.cmd_seen,
            "mode_cmd_ok": self.cmd_ok, "mode_cmd_reason": self.cmd_reason, "faults": getattr(self, "faults", 0),
            "streams": getattr(self, "stream_stats", None),
            # contracts this process compiled itself: always 0, the gateway compiles (issue 15 §1)
            "kernel_compiles": self.k.compiles,
        }).encode())
        self._stream_dirty = False
        self._stream_info_ns = time.monotonic_ns()

    def _write_cmd(self, now: int, damping: bool = False) -> int:
        """Write this tick's LowCmd (slot and log); returns the clock when the slot write was done
        (a fault event's ``damping_ns``)."""
        r, c = self.cmdrec, self.cmd
        self.cmd_seq += 1
        cmd_to_rec(c, r)
        r["seq"][0] = self.cmd_seq
        r["t_ns"][0] = now
        r["damping"][0] = int(damping)
        r["daemon_mode"][0] = L.MODE_CODE[self.mode]
        lc = self.k.last_commands
        if not damping and lc is not None:
            for h in HANDS:
                idx = self.rm.arm_motor_idx[h]
                r["tau_requested"][idx] = lc[h].tau_requested
                r["clamped"][idx] = lc[h].clamped
        else:
            r["tau_requested"][:] = r["tau"]
            r["clamped"][:] = 0.0
        self.sh.lowcmd.slot.write(r.raw[: L.LOWCMD.nbytes])
        written = self.clock()
        if damping:
            self.t_damping_written = written
        self.log.push(TOPIC_ID["/lowcmd"], now, r.raw, BIN)
        return written

    def _publish(self, now: int) -> None:
        k, imp = self.k, self.imp
        imp["tick"][0] = self.tick
        imp["t_ns"][0] = now
        imp["mode"][0] = L.MODE_CODE[self.mode]
        imp["mode_seq"][0] = self.guard.machine.mode_seq
        imp["applied_seq"][0] = self.applied_seq
        imp["fault_seq_seen"][0] = self.fault_seen
        imp["mode_cmd_done"][0] = self.cmd_seen
        imp["fault_code"][0] = self.fault_code
        imp["damping_since_ns"][0] = self.damping_since
        imp["hold_since_ns"][0] = self.hold_since if self.mode == "hold" else 0
        imp["calibrate"][0] = self.calibrate
        imp["stalls"][0] = self.guard.machine.stalls if self.guard.mode == Mode.ACTIVE else 0
        self.sh.imp.write(imp)
        if self.mode in ("hold", "active"):
            self._log_references(now)
        if self.tick % self.every == 0:
            self._kstate(now)
            if self.mode in ("hold", "active") and all(k.refgen[h].started for h in HANDS):
                pack(k.motion_snapshot(), self.snap, now, self.applied_seq)
                self.sh.snapshot.write(self.snap)

    def _log_references(self, now: int) -> None:
        k, r = self.k, self.refrec
        if self._ref_tail_id != self.contract_id:
            self._ref_tail_id = self.contract_id
            self._ref_tail = np.frombuffer((self.contract_id or "").encode(), dtype=np.uint8)
        v = self._refv
        for hi, h in enumerate(HANDS):
            ref = k.reference[h]
            if ref is None:
                continue
            core = k.refgen[h].core
            v["hand"][0] = hi
            v["motion"][0] = MOTION_CODE.get(core.name, 0)
            v["applied_seq"][0] = self.applied_seq
            v["pos"][:] = ref.target.pos
            v["quat"][:] = matrix_to_quat_wxyz(ref.target.rot)
            v["twist"][:] = ref.target.twist
            v["phase"][0] = ref.s
            v["rho"][0] = k.rho[h]
            v["nominal_pos"][:] = ref.nominal_pos
            v["nominal_quat"][:] = matrix_to_quat_wxyz(ref.nominal_rot)
            v["palm_pos"][:] = k.kin.palms[h].pos
            v["lead"][0] = ref.lead_m
            v["gate"][0] = ref.gate
            raw = r.raw if not self._ref_tail.size else np.concatenate([r.raw, self._ref_tail])
            self.log.push(self._ref_topic[h], now, raw, BIN)

    def _kstate(self, now: int) -> None:
        k, r = self.k, self.kst
        plan = k.plan
        r["t_ns"][0] = now
        r["applied_seq"][0] = self.applied_seq
        r["mode"][0] = L.MODE_CODE[self.mode]
        phase = 0.0
        for h in HANDS:
            v = self._kv[h]
            kin = k.kin.palms[h]
            ref = k.reference[h]
            th = k.theta[h]
            moving = bool(plan is not None and plan.moving.get(h, False))
            v["active"][0] = float(moving)
            v["palm_pos"][:] = kin.pos
            v["palm_quat"][:] = matrix_to_quat_wxyz(kin.rot)
            v["twist"][:] = kin.twist
            if ref is not None:
                v["nominal_pos"][:] = ref.nominal_pos
                v["nominal_quat"][:] = matrix_to_quat_wxyz(ref.nominal_rot)
                v["ref_pos"][:] = ref.target.pos
                v["ref_quat"][:] = matrix_to_quat_wxyz(ref.target.rot)
                v["lead"][0] = ref.lead_m
                v["gate"][0] = ref.gate
                v["done"][0] = float(ref.done)
                v["stale"][0] = float(ref.stale)
                v["phase"][0] = ref.s
                v["progress"][0] = ref.progress
                if moving:
                    phase = max(phase, ref.s)
            else:
                v["nominal_pos"][:] = v["ref_pos"][:] = kin.pos
                v["nominal_quat"][:] = v["ref_quat"][:] = v["palm_quat"]
                v["phase"][0] = v["progress"][0] = 0.0
            v["K"][:] = th.stiffness.reshape(-1)
            v["D"][:] = th.damping.reshape(-1)
            v["rho"][0] = k.rho[h]
            v["ff"][:] = th.feedforward
            v["confidence"][0] = k.wrench_confidence[h]
            act = k.impedance.out.limit_active[h] if k.impedance is not None else None
            if act is not None:
                v["limit"][:] = act
        r["phase"][0] = phase
        r["progress"][0] = k.progress() if plan is not None else 0.0
        write_anchor(k, r)
        self.sh.kstate.write(r)

