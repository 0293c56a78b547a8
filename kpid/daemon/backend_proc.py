"""The backend process: the simulated G1 in real time.

Every link period (``sim.link_hz``, 2 ms; on the real G1 ``rates.impedance_hz``): advance MuJoCo to the monotonic clock's now (at most
:data:`MAX_CATCHUP` periods per tick, and not while a kernel loop lags: the simulator waits for the
impedance, estimator and adaptation processes, :mod:`kpid.daemon.simclock`), publish the newest
LowState into the ``lowstate`` slot (and the log), apply the newest LowCmd from the ``lowcmd``
slot, and step the demo task. Damping instead of the host's command when the supervisor raises
``ctl.damp_override`` (the impedance process died) or when no new command arrived for
``safety.stale_loop_s`` (as a robot's own watchdog would; on the simulator, of simulated time). Ground-truth palm wrenches go to the
log at 100 Hz; the demo task's status to the ``task`` slot at 10 Hz; its stages to the ``demo``
slot by :class:`kpid.sim.stages.StageLoop` (the lockstep's own loop, on the simulator's clock):
the task's contract once the arms have held for a second with the estimator calibrated, and
after each stage that ends short of the task's goal, the task's revised stage (``inst.revise``).

Any exception in the loop sends the damping command, closes the backend (the G1 backend ramps
its ``arm_sdk`` weight out, or damps in ``lowcmd``) and ends the process with an error: the
supervisor then faults the daemon (a loop process died).
"""

from __future__ import annotations

import json
import math
import time

import numpy as np

from kpid.backend.lowlevel import LowCmd
from kpid.daemon import layout as L
from kpid.daemon.convert import damping_arms, rec_to_cmd, state_to_rec
from kpid.daemon.events import EventSink
from kpid.daemon.logrec import BIN, TOPIC_ID, WRENCH_GT
from kpid.daemon.proc import Child
from kpid.daemon.seqlock import Record
from kpid.daemon.simclock import WAITED_LOOPS, BeatWatch
from kpid.motor_order import ARMS_IDX

ARMS = np.asarray(ARMS_IDX)
MAX_CATCHUP = 5


class BackendChild(Child):
    name = "backend"

    def _open_mujoco(self):
        from kpid.backend.mujoco_backend import MujocoBackend

        cfg, spec = self.cfg, self.spec
        inst = None
        if spec.demo:
            from kpid.sim.tasks import get_task

            inst = get_task(spec.demo).instance(spec.demo_seed, spec.demo_params or None)
        be = MujocoBackend(cfg.model_path(), cfg.sim, scene=getattr(inst, "scene_path", None) if inst else None,
                           palms=dict(cfg.model.palms))
        t0 = time.monotonic_ns()
        be.reset(q_motor_init=inst.initial_q_motor() if inst is not None else None, t0_ns=t0)
        if inst is not None:
            inst.setup(be)
        viewer = None
        if spec.viewer:
            import mujoco.viewer

            viewer = mujoco.viewer.launch_passive(be.mj_model, be.mj_data)
        return be, inst, viewer, t0

    def run(self) -> int:
        cfg, sh = self.cfg, self.sh
        if cfg.backend == "g1":
            from kpid.backend.g1.backend import G1Backend

            be, inst, viewer, t0 = G1Backend.from_config(cfg), None, None, time.monotonic_ns()
            sim = False
        else:
            be, inst, viewer, t0 = self._open_mujoco()
            sim = True
        g1_fault = None
        imp_mode = None
        self.realtime()
        rate_hz = cfg.sim.link_hz if sim else cfg.rates.impedance_hz  # the simulated link; the G1: kpid's command rate
        period = int(round(1e9 / rate_hz))
        per_100hz = max(1, int(round(rate_hz / 100.0)))
        per_10hz = 10 * per_100hz
        st_rec = sh.lowstate.layout.record()
        gt = Record(WRENCH_GT)
        bst = sh.backend.layout.record()
        cmd = LowCmd()
        damp = LowCmd()
        damping_arms(damp, ARMS, cfg.safety.damping_kd_nms_rad)
        stale_cmd_ns = int(cfg.safety.stale_loop_s * 1e9)
        log = sh.log["backend"]
        ctl = self.ctl
        last_seq = -1
        last_cmd_ns = 0
        have_cmd = False
        kernel_faulted = False
        applied_kind = None  # "host" | "override" | "own"
        override_ns = damping_ns = 0
        demo = None
        if inst is not None:
            from kpid.sim.stages import StageLoop

            demo = StageLoop(inst)
        k = 0
        lowcmd = sh.lowcmd
        next_view = 0
        events = EventSink(sh.events["backend"], log)
        # the simulator waits for the kernel's loops (kpid.daemon.simclock): their beats, seen on its clock
        watch = BeatWatch(WAITED_LOOPS) if sim else None
        rows = [sh.beat_row(n) for n in WAITED_LOOPS]
        hz = {"impedance": cfg.rates.impedance_hz, "estimator": cfg.rates.estimator_hz,
              "adaptation": cfg.rates.adaptation_hz}
        loop_periods = {n: int(round(1e9 / hz[n])) for n in WAITED_LOOPS}
        wait_ns = int(round(cfg.sim.wait_for_loops_s * 1e9))
        holding_for = None
        held_ns = 0
        last_cmd_sim = 0
        be.advance(time.monotonic_ns())  # simulate the set-up time: start the loop in step with the clock
        now = time.monotonic_ns()
        try:
            for now in self.loop(period, on_ready=lambda: be.advance(time.monotonic_ns())):
                # real time, but a tick never simulates more than MAX_CATCHUP periods: when physics
                # is slower than real time (contact-heavy moments) the simulation lags the clock
                # (reported as the lag) instead of the backend taking the core in ever longer
                # catch-up steps; and it holds while a kernel loop has fallen behind it
                if sim:
                    holding_for = self._hold_for(watch, rows, be.t_ns, now, loop_periods, wait_ns)
                    if holding_for is None:
                        be.advance(min(now, be.t_ns + MAX_CATCHUP * period))
                    else:
                        held_ns += period
                else:
                    be.advance(now)
                s = be.read_state()
                if s is not None and s.seq != last_seq:  # a fresh state: its arrival sequence, not the robot's tick
                    last_seq = s.seq
                    state_to_rec(s, st_rec)
                    sh.lowstate.write(st_rec)
                    log.push(TOPIC_ID["/lowstate"], s.t_ns, st_rec.raw, BIN)
                new_cmd = lowcmd.read_new()
                if new_cmd:
                    rec_to_cmd(lowcmd.local, cmd)
                    last_cmd_ns = now
                    last_cmd_sim = be.t_ns if sim else now
                    have_cmd = True
                    if not sim:  # the kernel's fault reaches the G1 backend before its damping command does
                        faulted = lowcmd.local.get_int("daemon_mode") == L.MODE_CODE["fault"]
                        if faulted != kernel_faulted:
                            kernel_faulted = faulted
                            (be.kernel_fault if faulted else be.kernel_reset)(now)
                # a command goes out at the simulator's now (its link latency counts from there): stamped
                # with the wall clock while the simulator lags, it would reach the drivers that much late
                t_cmd = be.t_ns if sim else now
                override = ctl.get_int("damp_override") != 0
                # no new command for stale_loop_s: on the simulator, of simulated time (a paused host is no danger)
                own = have_cmd and ((be.t_ns - last_cmd_sim) if sim else (now - last_cmd_ns)) > stale_cmd_ns
                if override or own:
                    kind = "override" if override else "own"
                    if applied_kind != kind:
                        if s is not None:
                            damp.q[ARMS] = s.q[ARMS]
                        be.write_command(damp, t_cmd)
                        damping_ns = damping_ns or now
                        if kind == "override":
                            override_ns = now
                        applied_kind = kind
                elif new_cmd or applied_kind in ("override", "own"):
                    be.write_command(cmd, t_cmd)
                    applied_kind = "host"
                    damping_ns = (damping_ns or now) if lowcmd.local.get_int("damping") else 0
                    override_ns = 0
                t_sim = (be.t_ns - t0) * 1e-9 if sim else (now - t0) * 1e-9
                if inst is not None:
                    inst.update(be, t_sim)
                if sim and k % per_100hz == 0:
                    gt["left"][:] = be.palm_wrench_truth_kernel("left")
                    gt["right"][:] = be.palm_wrench_truth_kernel("right")
                    log.push(TOPIC_ID["/wrench_ground_truth"], now, gt.raw, BIN)
                if not sim and k % per_100hz == 0:
                    g1_fault, imp_mode = self._g1_watch(be, events, now, g1_fault, imp_mode)
                if inst is not None and k % per_10hz == 0:
                    self._task_status(inst, be, t_sim)
                if k % per_10hz == per_10hz // 2:
                    self._backend_info(be, sim, now, t_sim, holding_for, held_ns)
                if demo is not None and not demo.done and k % per_100hz == 0:
                    self._demo_step(demo, be, t_sim)
                bst["t_ns"][0] = now
                bst["sim_t_ns"][0] = (be.t_ns - t0) if sim else 0
                bst["override_applied_ns"][0] = override_ns
                bst["cmd_seq_applied"][0] = lowcmd.local.get_int("seq")
                bst["own_damping"][0] = int(applied_kind == "own")
                bst["damping_applied_ns"][0] = damping_ns
                bst["sim_clock_ns"][0] = be.t_ns if sim else 0
                bst["holding_for"][0] = 0 if holding_for is None else 1 + WAITED_LOOPS.index(holding_for)
                bst["held_ns"][0] = held_ns
                sh.backend.write(bst)
                if viewer is not None and now >= next_view:
                    if not viewer.is_running():
                        viewer = None
                    else:
                        viewer.sync()
                    next_view = now + 33_000_000
                k += 1
        except Exception as exc:  # noqa: BLE001 - damping and the backend's own stop, then die (a fault)
            self._fail(be, damp, exc, now)
            raise
        if viewer is not None:
            viewer.close()
        be.close()
        return 0

    def _g1_watch(self, be, events: EventSink, now: int, seen, imp_mode):
        """100 Hz, real G1: report the backend's own latched damping stop once (a ``fault`` event
        with ``source: backend``), and when the user resets the daemon (the impedance process
        leaves ``fault``), clear the backend's latch too — it refuses while the cause persists,
        which is reported. Returns the (fault, impedance mode) seen."""
        f = be.fault
        if f is not None and f is not seen:
            stop = "releasing the arms to the robot's controller" if be.phase in ("releasing", "released") else "damping stop"
            events.emit("fault", now, None, f"G1 backend {stop}: {f}",
                        {"source": "backend", "code": getattr(f, "code", ""), "damping_ns": now, "on_fault": be.params.on_fault})
        self._g1_warnings(be, events, now)
        imp = self.sh.imp
        imp.read()
        mode = imp.local.get_int("mode")
        if imp_mode == L.MODE_CODE["fault"] and mode != L.MODE_CODE["fault"] and be.fault is not None:
            try:
                be.reset_fault(now)
            except Exception as exc:  # noqa: BLE001 - the cause is still there: say so, stay damped
                events.emit("fault", now, None, f"G1 backend stays in its damping stop: {exc}",
                            {"source": "backend", "code": getattr(exc, "code", "")})
        return be.fault, mode

    def _g1_warnings(self, be, events: EventSink, now: int) -> None:
        """Motor code changes (raw, with what the mask makes of them) and motion mode changes as
        ``warning`` events (causes ``motor_status`` and ``motion_mode``); bounded by the backend's queues."""
        from kpid.backend.g1.diag import motor_label
        from kpid.kernel.safety import motor_status_text

        mask = int(be.params.motor_fault_mask)
        for t_ns, i, old, new in be.diag.drain_changes():
            txt = motor_status_text(new) if new else "0 (cleared)"
            events.emit("warning", now, None, f"{motor_label(i)} reports motorstate {txt} (was 0x{old:x})",
                        {"cause": "motor_status", "motor": motor_label(i).split(" ")[0], "index": i, "code": new,
                         "previous": old, "text": txt, "faults": bool(new & mask), "t_ns": t_ns})
        while be.motion_changes:
            t_ns, old, new = be.motion_changes.popleft()
            events.emit("warning", now, None, f"the robot's motion mode is now {new!r} (was {old!r})",
                        {"cause": "motion_mode", "name": new, "previous": old, "t_ns": t_ns})

    def _hold_for(self, watch: BeatWatch, rows, sim_ns: int, now: int, periods: dict, wait_ns: int) -> str | None:
        """The kernel loop the simulator waits for this tick, or None (run). No waiting while the
        supervisor reports a fault (a dead loop must not freeze the arms' damping) or once the
        daemon is stopping; a loop not yet ready is not waited for."""
        ready = [bool(r[L.BEAT_READY]) for r in rows]
        watch.see([int(r[L.BEAT_COUNT]) for r in rows], sim_ns, now, ready)
        ctl = self.ctl
        if ctl.get_int("fault_active") or ctl.get_int("shutdown") != L.RUN:
            return None
        return watch.holding(sim_ns, periods, wait_ns, dict(zip(WAITED_LOOPS, ready)))

    def _backend_info(self, be, sim: bool, now: int, t_sim: float, holding_for: str | None = None,
                      held_ns: int = 0) -> None:
        """10 Hz: what the backend says of itself, for the status (flat JSON)."""
        if sim:
            info = {"sim_time_s": round(t_sim, 3), "realtime_lag_ms": round((now - be.t_ns) * 1e-6, 3),
                    "waiting_for": holding_for, "held_s": round(held_ns * 1e-9, 3),
                    # the monotonic clock at simulated time 0: sim time = monotonic - sim_t0_ns - lag (kpid state)
                    "sim_t0_ns": int(be.t_ns - round(t_sim * 1e9))}
        else:
            info = dict(be.stats())
            f = info.pop("fault", None)
            info["fault_code"] = None if not f else str(f.get("code"))
            info["fault_reason"] = None if not f else str(f.get("reason"))
        self.sh.backend_info.write(json.dumps(info).encode())

    def _task_status(self, inst, be, t_sim: float) -> None:
        try:
            st = inst.status(be, t_sim)
        except Exception as exc:  # noqa: BLE001 - a task bug must not stop the robot
            self.sh.task.write(json.dumps({"error": str(exc)}).encode())
            return
        metrics = {k: (v if not isinstance(v, float) or math.isfinite(v) else None) for k, v in
                   dict(getattr(st, "metrics", {}) or {}).items() if isinstance(v, (int, float, str, bool))}
        self.sh.task.write(json.dumps({
            "task": self.spec.demo, "t_s": round(t_sim, 3), "progress": float(getattr(st, "progress", 0.0)),
            "success": bool(getattr(st, "success", False)), "failed": bool(getattr(st, "failed", False)),
            "reason": str(getattr(st, "reason", "") or ""), "metrics": metrics,
        }).encode())

    def _fail(self, be, damp: LowCmd, exc: BaseException, now: int) -> None:
        """The loop raised: damping command, the backend's own stop, an event naming the error."""
        try:
            s = be.read_state()
            if s is not None:
                damp.q[ARMS] = s.q[ARMS]
            be.write_command(damp, time.monotonic_ns())
        except Exception:  # noqa: BLE001 - the backend itself may be what broke
            pass
        try:
            EventSink(self.sh.events["backend"], self.sh.log["backend"]).emit(
                "fault", now, None, f"backend error: {type(exc).__name__}: {exc}",
                {"source": "backend", "code": "process died", "damping_ns": time.monotonic_ns()})
        except Exception:  # noqa: BLE001
            pass
        try:
            be.close()
        except Exception:  # noqa: BLE001
            pass

    def _demo_step(self, demo, be, t_sim: float) -> None:
        """The demo's stages (100 Hz): :class:`kpid.sim.stages.StageLoop` on the simulator's clock,
        with the impedance process's mode and the estimator's calibration; a contract it returns
        goes to the ``demo`` slot (the gateway accepts it like any other)."""
        from kpid.kernel.safety import Mode

        imp = self.sh.imp
        imp.read()
        w = self.sh.wrench
        w.read()
        c = demo.step(t_sim, Mode(imp.local.get_int("mode")), bool(w.local.get_int("calibrated")), be,
                      imp.local.get_int("stalls"))
        if c is not None:
            self._publish(c)

    def _publish(self, contract) -> None:
        from kpid.wire import encode

        self.sh.demo.write(encode(contract))
