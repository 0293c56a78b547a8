"""The supervisor (the main process of ``kpid run``): starts, watches and stops the children.

- Creates the shared memory (:mod:`kpid.daemon.layout`), starts backend, impedance,
  estimator, adaptation, gateway and logger with the ``forkserver`` start method (the server
  preloads numpy, pinocchio, MuJoCo and kpid once; Zenoh is opened only in the gateway), waits
  until every one is ready, raises ``ctl.ready`` (the gateway then declares ``alive``) and tells
  systemd ``READY=1``.
- Watches heartbeats (every loop beats once per tick) and exit codes at 200 Hz. A loop process
  that died or is silent for ``safety.stale_loop_s`` is a fault (on the simulated robot: of the
  simulator's time, or ``[sim] hung_s`` of wall-clock time; :mod:`kpid.daemon.simclock`):
  ``ctl.fault`` is raised with the process's bit in ``ctl.fault_mask`` (and why, in ``sup_info``),
  the impedance process damps the arms in its next tick and publishes one fault event per
  process; if the impedance process itself is the one, ``ctl.damp_override`` makes the backend
  apply damping and the supervisor publishes the event (with the time it noticed and the time
  the backend applied damping) and the ``mode_changed`` from the mode the impedance process last
  reported. Gateway or logger deaths are not arm faults: they are restarted.
- Prints a progress line (mode, the contract that runs, phase, progress, the demo's figures, the
  simulator's lag when it is behind, ``FAULT: <reason>`` with what to do), and when the run ends
  a summary: every fault it saw, the simulator's time against the wall clock, the demo's
  outcome. A demo run that ends in fault exits 1.
- Relays mode commands (gateway -> ``mode_req``) to the impedance process (``ctl.mode_cmd``)
  and answers (``mode_rep``): a request's first step runs in the iteration it is seen, and while
  its command is with the impedance process the supervisor checks every 1 ms (the gateway queues
  the other requests and sends them one at a time).
  ``reset`` first restarts every dead or silent process and clears the supervisor's fault, then
  resets the impedance process (fault -> hold).
- Shutdown (SIGTERM, SIGINT, ``--duration``): arms to damping (phase DAMP, until the backend
  applied it), loops and gateway stop (STOP), the logger drains and closes the file (FINAL);
  exit 0. A clean stop is not a fault: once stopping, a child that stops beating or exits 0 is
  doing as told; one that crashes, or does not stop within its join timeout (killed), is reported
  as a fault "while stopping" (printed, in the summary, a ``fault`` event).
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import signal
import sys
import time
from multiprocessing.connection import wait as _wait_sentinels

from kpid.daemon import layout as L
from kpid.daemon import sdnotify
from kpid.daemon.events import EventSink
from kpid.daemon.leftovers import clean as clean_leftovers
from kpid.daemon.entry import child_main
from kpid.daemon.proc import ChildSpec
from kpid.daemon.shm import Arena, remove_stale, segment_name
from kpid.daemon.simclock import WAITED_LOOPS, BeatWatch, silent_reason
from kpid.errors import KpidError
from kpid.kernel.safety import Fault

CHILDREN: tuple[str, ...] = ("logger", "backend", "estimator", "adaptation", "impedance", "gateway")
READY_TIMEOUT_S = 180.0
RESTART_TIMEOUT_S = 90.0
PERIOD_S = 0.005
REQUEST_PERIOD_S = 0.001  # the period while a mode command is with the impedance process (answer due in a tick or two)
FORKSERVER_PRELOAD = ["kpid.daemon.forkserver_name", "kpid.daemon.children"]
#: the gateway and the logger are restarted when silent this long [s] (the logger beats after each ring it
#: empties: silent means not running at all; restarting a merely slow logger would only split the log)
NONLOOP_SILENT_S = {"gateway": 3.0, "logger": 10.0}
SHOW_LAG_MS = 100.0  # the progress line shows the simulator's lag behind real time from this much on


def listen_endpoints(path) -> list[str]:
    """The ``listen.endpoints`` of a Zenoh JSON5 config (best effort, for the banner)."""
    import re

    try:
        text = open(path).read()
    except OSError:
        return []
    text = re.sub(r"//[^\n]*", "", text)
    m = re.search(r"listen\s*:\s*\{[^}]*?endpoints\s*:\s*\[([^\]]*)\]", text, re.S)
    return re.findall(r"[\"']([^\"']+)[\"']", m.group(1)) if m else []


def zenoh_security(path) -> str:
    """How the daemon's Zenoh config guards it (TLS, client certificates, access control), for the banner."""
    from kpid.zenoh_session import read_zenoh_config, security_summary

    try:
        return security_summary(read_zenoh_config(path, "router"))
    except KpidError as exc:
        return f"unknown ({exc})"


class DaemonError(KpidError):
    """The daemon could not start (a child failed before it was ready, a bad option)."""


class Supervisor:
    def __init__(self, cfg, *, config_path: str | None, overrides: dict, demo: str | None = None, demo_seed: int = 0,
                 demo_params: dict | None = None,
                 viewer: bool = False, duration_s: float | None = None, log_dir: str | None = None,
                 logging: bool = True, auto_enable: bool = True, quiet: bool = False, out=sys.stderr):
        self.cfg = cfg
        self.duration_s = duration_s
        self.quiet = quiet
        self.out = out
        self.tty = hasattr(out, "isatty") and out.isatty()
        self.logging = logging and cfg.logging.enabled
        self.model_label = "builtin:g1" if not cfg.model.path else str(cfg.model_path())
        self.base_spec = dict(config_path=config_path, overrides=overrides, demo=demo, demo_seed=demo_seed,
                              demo_params=dict(demo_params or {}), viewer=viewer,
                              log_dir=log_dir, logging=self.logging, auto_enable=auto_enable,
                              model_label=self.model_label)
        self.auto_enable = auto_enable
        self.procs: dict[str, mp.Process] = {}
        self.failed: set[str] = set()
        self.stop_reason: str | None = None
        self.ctx = None
        self.arena: Arena | None = None
        self._req = None
        self._req_seen = 0
        self._req_fast = False  # a mode command is with the impedance process: check every REQUEST_PERIOD_S
        self._pending_override_event = None
        self._last_print = 0.0
        self._progress_len = 0
        self.sim = cfg.backend == "mujoco"  # staleness on the simulator's clock (kpid.daemon.simclock)
        self.watch = BeatWatch(L.LOOPS)
        self._old_sim_clock: int | None = None
        #: every fault of the run as (seconds since ready, text), for the summary
        self.faults: list[tuple[float, str]] = []
        self._why: dict[str, str] = {}
        self._stopped: set[str] = set()  # children seen gone while stopping (:meth:`_stop_watch`)
        self._info_seq = 0
        self._imp_faults = 0
        self.t_ready = time.monotonic()
        self.final_mode: str | None = None
        self.final_task: dict | None = None
        self.final_backend: dict | None = None
        self.t_stop: float | None = None
        self._all_log_files: list[str] = []  # every log file of the run (a restarted logger starts a new one)

    # -- start ---------------------------------------------------------------------------------
    def _spec(self, name: str) -> ChildSpec:
        meta = {"robot": self.cfg.robot, "backend": self.cfg.backend, "model": self.model_label,
                "demo": self.base_spec["demo"] or "", "config": self.cfg.source, "kpid_pid": str(os.getpid())}
        if self.base_spec["demo_params"]:
            meta["demo_params"] = json.dumps(self.base_spec["demo_params"])
        return ChildSpec(name=name, shm_name=self.arena.name, metadata=meta, **self.base_spec)

    def _start(self, name: str) -> None:
        row = self.sh.beat_row(name)
        row[:] = 0
        # a restarted process beats afresh; a new simulator starts a new clock, so the loops that wait
        # for it count their silence from its first state too (not across the restart's jump)
        if name in self.watch.names:
            self.watch.forget(name)
        if name == "backend" and self.sim:
            self._old_sim_clock = self._sim_clock()  # until the new simulator writes its own clock
        p = self.ctx.Process(target=child_main, args=(self._spec(name),), name=f"kpid-{name}", daemon=True)
        p.start()
        self.procs[name] = p

    def _children(self) -> tuple[str, ...]:
        return tuple(c for c in CHILDREN if c != "logger" or self.logging)

    def _write_ctl(self, **fields) -> None:
        rec = self._ctl
        for k, v in fields.items():
            rec[k][0] = v
        self.sh.ctl.write(rec)

    def start(self) -> None:
        cfg = self.cfg
        gone = clean_leftovers()  # what killed daemons left in /dev/shm (kpid.daemon.leftovers)
        remove_stale(cfg.robot)
        if gone and not self.quiet:
            print(f"kpid: {gone.text()}", file=self.out, flush=True)
        self.arena = Arena.create(segment_name(cfg.robot), L.regions())
        self.sh = L.Shared(self.arena)
        self.sup_beat = self.sh.beat_row("supervisor")
        self.sup_beat[L.BEAT_PID] = os.getpid()
        self.sup_beat[L.BEAT_STARTED_NS] = time.monotonic_ns()
        self.events = EventSink(self.sh.events["supervisor"], self.sh.log["supervisor"])
        self._ctl = self.sh.ctl.layout.record()
        self._write_ctl(epoch_ns=time.monotonic_ns(), auto_enable=int(self.auto_enable), logging=int(self.logging))
        self._beat()
        try:
            self.ctx = mp.get_context("forkserver")
            self.ctx.set_forkserver_preload(FORKSERVER_PRELOAD)
        except ValueError:
            self.ctx = mp.get_context("spawn")
        for name in self._children():
            self._start(name)
        self._wait_ready(self._children(), READY_TIMEOUT_S, starting=True)
        self._write_ctl(ready=1)
        self._print_warnings()
        if self.auto_enable:
            t_end = time.monotonic() + 15.0
            while time.monotonic() < t_end and self._imp_mode() != "hold":
                self._beat()
                time.sleep(0.01)
            self._write_ctl(auto_enable=0)  # only the first impedance process enables itself
        self.t_ready = time.monotonic()
        sdnotify.notify("READY=1")
        self._banner()

    def _beat(self) -> int:
        now = time.monotonic_ns()
        self.sup_beat[L.BEAT_COUNT] += 1
        self.sup_beat[L.BEAT_NS] = now
        return now

    def _wait_ready(self, names, timeout_s: float, starting: bool = False) -> bool:
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            self._beat()
            if self.stop_reason and starting:
                raise DaemonError(f"stopped by {self.stop_reason} while starting")
            pending = []
            for n in names:
                p = self.procs[n]
                if not p.is_alive():
                    if starting:
                        raise DaemonError(f"the {n} process exited during start-up (exit code {p.exitcode}); see its message above")
                    return False
                if not self.sh.beat_row(n)[L.BEAT_READY]:
                    pending.append(n)
            if not pending:
                return True
            time.sleep(0.02)
        if starting:
            raise DaemonError(f"start-up timed out after {timeout_s:.0f} s waiting for {', '.join(pending)}")
        return False

    def _print_warnings(self) -> None:
        seen = []
        for n in self._children():
            _, data = self.sh.notes[n].read_bytes()
            if data:
                for w in json.loads(data).get("warnings", []):
                    if w not in seen:
                        seen.append(w)
        for w in seen:
            print(f"kpid: warning: {w}", file=self.out, flush=True)

    def log_file(self) -> str | None:
        _, data = self.sh.loginfo.read_bytes()
        return json.loads(data).get("file") if data else None

    def _banner(self) -> None:
        cfg = self.cfg
        if self.quiet:
            return
        eps = listen_endpoints(cfg.zenoh_config_path())
        lines = [
            f"kpid: robot {cfg.robot}, backend {cfg.backend}, model {self.model_label}"
            + (f", demo {self.base_spec['demo']}" if self.base_spec["demo"] else "")
            + (" (" + " ".join(f"{k}={v}" for k, v in self.base_spec["demo_params"].items()) + ")"
               if self.base_spec["demo_params"] else ""),
            f"kpid: Zenoh on {', '.join(eps) or cfg.zenoh_config_path()} (keys kpi/{cfg.robot}/...), mode {self._mode()}",
            f"kpid: Zenoh security: {zenoh_security(cfg.zenoh_config_path())}",
            f"kpid: log {self.log_file() or 'off'}",
        ]
        for ln in lines:
            print(ln, file=self.out, flush=True)

    # -- watch -----------------------------------------------------------------------------------
    def _imp_mode(self) -> str:
        from kpid.wire import MODES

        self.sh.imp.read()
        c = self.sh.imp.local.get_int("mode")
        return MODES[c] if 0 <= c < len(MODES) else "idle"

    def _mode(self) -> str:
        if self._ctl.get_int("fault_active") or "impedance" in self.failed:
            return "fault"
        return self._imp_mode()

    def _sim_clock(self) -> int:
        """The simulator's clock (its simulated now, monotonic-clock scale; 0 before it reports)."""
        self.sh.backend.read()
        return self.sh.backend.local.get_int("sim_clock_ns")

    def _silent(self, name: str, row, now: int, sim_now: int) -> str | None:
        """Why loop ``name`` counts as silent (kpid.daemon.simclock), or None."""
        if not row[L.BEAT_READY]:
            return None
        s = self.cfg.safety
        if not self.sim:
            return silent_reason(name, sim=False, wall_silence_ns=now - int(row[L.BEAT_NS]), sim_silence_ns=None,
                                 stale_loop_s=s.stale_loop_s, hung_s=self.cfg.sim.hung_s)
        sim_silence = None if name not in WAITED_LOOPS or not sim_now else self.watch.sim_silence_ns(name, sim_now)
        wall = now
        if name in WAITED_LOOPS:
            # a loop waits for the simulator's states: while the simulator itself is stopped (a paused or
            # hung backend: its own fault), the loops' wall-clock silence stops counting
            if "backend" in self.failed:
                return None
            wall = min(now, int(self.sh.beat_row("backend")[L.BEAT_NS]) + int(s.stale_loop_s * 1e9))
        return silent_reason(name, sim=True, wall_silence_ns=self.watch.wall_silence_ns(name, wall),
                             sim_silence_ns=sim_silence, stale_loop_s=s.stale_loop_s, hung_s=self.cfg.sim.hung_s)

    def _check(self, now: int) -> None:
        sim_now = self._sim_clock() if self.sim else 0
        if self.sim and self._old_sim_clock is not None:
            # a restarted simulator: the slot still holds the old one's clock (a jump ahead when the new one
            # writes). The loops that wait for it count their silence from the new clock's first value.
            if sim_now == self._old_sim_clock:
                sim_now = 0
            else:
                self._old_sim_clock = None
        if self.sim:
            rows = [self.sh.beat_row(n) for n in L.LOOPS]
            ready = [bool(r[L.BEAT_READY]) and (sim_now != 0 or n not in WAITED_LOOPS) for n, r in zip(L.LOOPS, rows)]
            self.watch.see([int(r[L.BEAT_COUNT]) for r in rows], sim_now, now, ready)
        for name, p in list(self.procs.items()):
            if name in self.failed:
                continue
            row = self.sh.beat_row(name)
            alive = p.is_alive()
            if name in L.LOOPS and self.stop_reason is not None:
                # stopping (a signal came while this check ran): a loop that stops beating or exits 0
                # is stopping too, not a fault; one that crashes still is
                if not alive and p.exitcode not in (0, None):
                    self._fault(name, "process died", now, p.exitcode)
                continue
            if name in L.LOOPS:
                why = None if not alive else self._silent(name, row, now, sim_now)
                if alive and why is None:
                    continue
                what = "process died" if not alive else "process silent"
                self._fault(name, what, now, p.exitcode, why)
                continue
            silent = alive and row[L.BEAT_READY] and now - int(row[L.BEAT_NS]) > NONLOOP_SILENT_S.get(name, 3.0) * 1e9
            if alive and not silent:
                continue
            if self.stop_reason:
                continue
            print(f"kpid: the {name} process {'exited (code %s)' % p.exitcode if not alive else 'stopped beating'};"
                  " restarting it", file=self.out, flush=True)
            if alive:
                p.kill()
                p.join(2)
            if name == "logger":
                self._note_log_files()  # the files of the logger that goes: kept for the summary and --plot
            self._start(name)

    def _note_log_files(self) -> None:
        _, li = self.sh.loginfo.read_bytes()
        try:
            info = json.loads(li) if li else {}
        except ValueError:
            return
        for f in info.get("files") or ([info["file"]] if info.get("file") else []):
            if f not in self._all_log_files:
                self._all_log_files.append(f)

    def _fault(self, name: str, what: str, now: int, exitcode, why: str | None = None) -> None:
        self.failed.add(name)
        i = L.PROCS.index(name)
        code = int(Fault.from_text(what))
        detail = f" (exit code {exitcode})" if exitcode is not None else (f" ({why})" if why else "")
        self._why[name] = f"{what}{detail}"
        self.sh.sup_info.write(json.dumps({"faults": self._why}).encode())  # before ctl: the impedance reads it then
        codes = self._ctl["fault_codes"]
        codes[i] = code
        fields = dict(fault_seq=self._ctl.get_int("fault_seq") + 1, fault_code=code, fault_proc=i, fault_noticed_ns=now,
                      fault_active=1, fault_mask=self._ctl.get_int("fault_mask") | (1 << i))
        if name == "impedance":
            fields.update(damp_override=1, override_since_ns=now)
            self._pending_override_event = (now, what, exitcode, self._imp_mode())
        self._write_ctl(**fields)
        self.faults.append((time.monotonic() - self.t_ready, f"the {name} {what}{detail}"))
        if not self.quiet:
            self._clear_progress()
            print(f"kpid: FAULT: the {name} {what}{detail}; arms to damping. When the cause is gone: kpid mode reset",
                  file=self.out, flush=True)

    def _override_event(self, now: int) -> None:
        """The fault event for a dead impedance process, once the backend reports damping applied."""
        if self._pending_override_event is None:
            return
        noticed, what, code, mode_before = self._pending_override_event
        self.sh.backend.read()
        applied = self.sh.backend.local.get_int("override_applied_ns")
        if applied < noticed and now - noticed < 500_000_000:
            return
        self._pending_override_event = None
        detail = {"code": what, "source": "supervisor", "process": "impedance", "noticed_ns": noticed,
                  "damping_ns": applied if applied >= noticed else None, "exit_code": code}
        if applied >= noticed:
            detail["latency_s"] = round((applied - noticed) * 1e-9, 6)
        why = self._why.get("impedance")
        if why and why != what:
            detail["why"] = why
        self.events.emit("fault", now, None, f"impedance {what}", detail)
        if mode_before != "fault":  # the mode the impedance process last reported: the daemon leaves it now
            self.events.emit("mode_changed", now, None, f"impedance {what}", {"from": mode_before, "to": "fault"})

    # -- mode requests ---------------------------------------------------------------------------
    def _poll_requests(self) -> None:
        """Step the mode request in hand (:meth:`_handle`); when it is done, or none was in hand,
        take the gateway's next one and run its first step now (a command reaches the impedance
        process in the iteration the request is seen; while it is there the supervisor checks
        every :data:`REQUEST_PERIOD_S`, so a plain command is answered in a few ms)."""
        if self._req is not None:
            try:
                next(self._req)
                return
            except StopIteration:
                self._req = None
        s, data = self.sh.mode_req.read_bytes(self._req_seen)
        if data is None or s <= self._req_seen:
            return
        self._req_seen = s
        try:
            req = json.loads(data)
        except ValueError:
            return  # a torn or foreign write: the gateway times out and says so
        self._req = self._handle(req)
        try:
            next(self._req)
        except StopIteration:
            self._req = None

    def _reply(self, seq: int, ok: bool, mode: str, reason: str | None) -> None:
        self.sh.mode_rep.write(json.dumps({"seq": seq, "ok": ok, "mode": mode, "reason": reason}).encode())

    def _handle(self, req: dict):
        """A mode request, run a step per supervisor iteration (a generator)."""
        seq, cmd = int(req["seq"]), str(req["cmd"])
        if cmd == "reset" and (self.failed or self._ctl.get_int("fault_active")):
            broken = sorted(self.failed)
            for n in broken:
                p = self.procs[n]
                if p.is_alive():
                    p.kill()
                    p.join(2)
            for n in broken:
                self._start(n)
            t_end = time.monotonic() + RESTART_TIMEOUT_S
            while True:
                yield
                if all(self.procs[n].is_alive() and self.sh.beat_row(n)[L.BEAT_READY] for n in broken):
                    break
                dead = [n for n in broken if not self.procs[n].is_alive()]
                if dead or time.monotonic() > t_end:
                    self._reply(seq, False, "fault", f"restarting {', '.join(dead or broken)} failed")
                    return
            self.failed.clear()
            self._why.clear()
            self.sh.sup_info.write(json.dumps({"faults": {}}).encode())
            self._pending_override_event = None
            self._ctl["fault_codes"][:] = 0
            self._write_ctl(fault_active=0, damp_override=0, override_since_ns=0, fault_mask=0)
            for _ in range(4):  # let the backend see the override cleared, the loops beat
                yield
        if "impedance" in self.failed or not self.procs["impedance"].is_alive():
            self._reply(seq, False, "fault", "the impedance process is not running: send mode/reset")
            return
        cs = self._ctl.get_int("mode_cmd_seq") + 1
        self._write_ctl(mode_cmd_seq=cs, mode_cmd=L.CMD_CODE[cmd])
        t_end = time.monotonic() + 5.0
        self._req_fast = True  # the answer is due within an impedance tick or two: look every 1 ms
        try:
            while time.monotonic() < t_end:
                yield
                _, data = self.sh.imp_info.read_bytes()
                info = json.loads(data) if data else {}
                if info.get("mode_cmd_seq", 0) >= cs:
                    mode = "fault" if self._ctl.get_int("fault_active") else info.get("mode", "idle")
                    self._reply(seq, bool(info.get("mode_cmd_ok")), mode, info.get("mode_cmd_reason"))
                    return
            self._reply(seq, False, self._mode(), "the impedance process did not answer")
        finally:
            self._req_fast = False

    # -- progress ----------------------------------------------------------------------------------
    def _clear_progress(self) -> None:
        if self.tty and self._progress_len:
            print("\r" + " " * self._progress_len + "\r", end="", file=self.out, flush=True)
            self._progress_len = 0

    def _poll_info(self) -> None:
        """Note each new entry into fault the impedance process reports (its ``faults`` count), for
        the summary; the supervisor's own process faults are noted where they are raised."""
        s, data = self.sh.imp_info.read_bytes(self._info_seq)
        if data is None or s <= self._info_seq:
            return
        self._info_seq = s
        try:
            info = json.loads(data)
        except ValueError:
            return
        n = int(info.get("faults") or 0)
        if n < self._imp_faults:  # a restarted impedance process counts from 0
            self._imp_faults = 0
        if n > self._imp_faults:
            self._imp_faults = n
            reason = info.get("fault_reason") or "fault"
            t = time.monotonic() - self.t_ready
            if not any(abs(t - t0) < 1.0 and (reason in txt or txt.endswith(reason)) for t0, txt in self.faults):
                self.faults.append((t, str(reason)))

    def _backend_info(self) -> dict:
        _, data = self.sh.backend_info.read_bytes()
        try:
            return json.loads(data) if data else {}
        except ValueError:
            return {}

    def _task(self) -> dict:
        _, data = self.sh.task.read_bytes()
        try:
            return json.loads(data) if data else {}
        except ValueError:
            return {}

    def progress_line(self) -> str:
        sh = self.sh
        sh.kstate.read()
        k = sh.kstate.local
        _, info = sh.imp_info.read_bytes()
        info = json.loads(info) if info else {}
        mode = self._mode()
        parts = [f"t={time.monotonic() - self.t_ready:6.1f}s", f"mode={mode}"]
        cid = info.get("contract_id")  # the contract that runs (the demo's or any other)
        parts.append(f"contract={cid or '-'}")
        if cid:
            parts.append(f"phase={float(k['phase'][0]):.2f}s progress={float(k['progress'][0]):.2f}")
        if self.sim:
            b = self._backend_info()
            lag = b.get("realtime_lag_ms")
            if isinstance(lag, (int, float)) and lag >= SHOW_LAG_MS:
                parts.append(f"sim-lag={lag * 1e-3:.2f}s" + (f" (waiting for {b['waiting_for']})" if b.get("waiting_for") else ""))
        task = self._task()
        if task:
            t = task
            m = t.get("metrics", {})
            if "revolutions" in m and m["revolutions"] is not None:
                parts.append(f"revolutions={m['revolutions']:.2f}")
                if m.get("max_revolutions") is not None and m["max_revolutions"] > m["revolutions"] + 0.005:
                    parts.append(f"(max {m['max_revolutions']:.2f})")
            if t.get("success"):
                parts.append(f"task=success ({t['reason']})" if t.get("reason") else "task=success")
            elif t.get("failed"):
                parts.append(f"task=failed ({t.get('reason', '')})")
        if mode == "fault":
            if self.failed:
                reason = "; ".join(f"the {n} {self._why.get(n, 'process failed')}" for n in sorted(self.failed))
            else:
                reason = info.get("fault_reason") or "fault"
            parts.append(f"FAULT: {reason} (arms damped; when the cause is gone: kpid mode reset)")
        return "[kpid " + self.cfg.robot + "] " + " ".join(parts)

    def _show_progress(self) -> None:
        if self.quiet:
            return
        now = time.monotonic()
        every = 0.2 if self.tty else 5.0
        if now - self._last_print < every:
            return
        self._last_print = now
        line = self.progress_line()
        if self.tty:
            pad = max(0, self._progress_len - len(line))
            print("\r" + line + " " * pad, end="", file=self.out, flush=True)
            self._progress_len = len(line)
        else:
            print(line, file=self.out, flush=True)

    # -- run / stop --------------------------------------------------------------------------------
    def _on_signal(self, signum, _frame) -> None:
        self.stop_reason = signal.Signals(signum).name

    def install_signals(self) -> None:
        signal.signal(signal.SIGTERM, self._on_signal)
        signal.signal(signal.SIGINT, self._on_signal)

    def run(self) -> int:
        wd = sdnotify.watchdog_period_s()
        next_wd = 0.0
        try:
            while self.stop_reason is None:
                now = self._beat()
                self._check(now)
                self._override_event(now)
                self._poll_info()
                self._poll_requests()
                self._show_progress()
                if wd is not None and time.monotonic() >= next_wd:
                    sdnotify.notify("WATCHDOG=1")
                    next_wd = time.monotonic() + wd
                if self.duration_s is not None and time.monotonic() - self.t_ready >= self.duration_s:
                    self.stop_reason = f"--duration {self.duration_s:g} s"
                self._sleep()
        finally:
            self.shutdown()
        return self.exit_code()

    def _sleep(self) -> None:
        """Wait :data:`PERIOD_S`, or less: until a running child process exits (its sentinel), so a
        death is seen as a death the moment the kernel reports it, not at the next period (and
        never first as a silence). Children already known dead or failed are not waited on."""
        period = REQUEST_PERIOD_S if self._req is not None and self._req_fast else PERIOD_S
        sentinels = [p.sentinel for n, p in self.procs.items() if n not in self.failed and p.is_alive()]
        if sentinels:
            _wait_sentinels(sentinels, timeout=period)
        else:
            time.sleep(period)

    def exit_code(self) -> int:
        """0, or 1 for a demo run that ended in fault (the demo did not finish the way it should)."""
        return 1 if self.base_spec["demo"] and self.final_mode == "fault" else 0

    def summary(self) -> list[str]:
        """The end-of-run summary: faults, the simulator's time against the wall clock, the demo's outcome."""
        lines = []
        if self.faults:
            lines.append(f"kpid: {len(self.faults)} fault(s) in this run:")
            lines += [f"kpid:   t={t:7.1f}s {txt}" for t, txt in self.faults]
        else:
            lines.append("kpid: no faults in this run")
        b = self.final_backend or {}
        if self.sim and "sim_time_s" in b:
            wall = (self.t_stop or time.monotonic()) - self.t_ready
            lines.append(f"kpid: simulator: {b['sim_time_s']:.1f} s simulated, {b.get('realtime_lag_ms', 0) * 1e-3:.2f} s "
                         f"behind real time at the end, {b.get('held_s', 0.0):.2f} s held waiting for a loop "
                         f"({wall:.1f} s since ready)")
        t = self.final_task or {}
        if self.base_spec["demo"] and t:
            m = t.get("metrics", {})
            outcome = "success" if t.get("success") else ("failed" if t.get("failed") else "not finished")
            extra = f", {m['revolutions']:.2f} revolutions" if isinstance(m.get("revolutions"), (int, float)) else ""
            why = f" ({t['reason']})" if t.get("reason") else ""
            lines.append(f"kpid: demo {t.get('task', self.base_spec['demo'])}: {outcome}{why}, progress "
                         f"{float(t.get('progress', 0.0)):.2f}{extra}; mode at the end: {self.final_mode}")
        elif self.final_mode is not None:
            lines.append(f"kpid: mode at the end: {self.final_mode}")
        if self.exit_code():
            lines.append("kpid: the demo ended in fault: exit status 1")
        return lines

    def shutdown(self) -> None:
        if self.arena is None:
            return
        sdnotify.notify("STOPPING=1")
        self._clear_progress()
        self.t_stop = time.monotonic()
        try:  # what the run ended in, before the arms are damped for the stop
            self._poll_info()
            self.final_mode = self._mode()
            self.final_task = self._task()
            self.final_backend = self._backend_info()
        except Exception:  # noqa: BLE001 - a summary must not stop the shutdown
            pass
        if not self.quiet:
            print(f"kpid: stopping ({self.stop_reason or 'error'}): arms to damping", file=self.out, flush=True)
        now = time.monotonic_ns()
        self._write_ctl(shutdown=L.DAMP)
        t_end = time.monotonic() + 0.3
        while time.monotonic() < t_end:  # until the backend applied a damping command
            self._stop_watch(self._beat())
            self.sh.backend.read()
            if self.sh.backend.local.get_int("damping_applied_ns") >= now or not self._alive("backend"):
                break
            time.sleep(0.002)
        self._stop_watch(self._beat())
        self._write_ctl(shutdown=L.STOP)
        for name in self._children():
            if name == "logger":
                continue
            self._join(name)
        self._write_ctl(shutdown=L.FINAL)
        if "logger" in self.procs:
            self._join("logger", 20.0)
        log = self.log_file()
        _, li = self.sh.loginfo.read_bytes()
        info = json.loads(li) if li else {}
        self.sh = None
        self.arena.close()
        self.arena = None
        self.log_files = list(self._all_log_files)
        for f in (info.get("files") or [log]) if log else []:
            if f not in self.log_files:
                self.log_files.append(f)
        if not self.quiet and log:
            files = self.log_files
            print(f"kpid: log {', '.join(files)} ({info.get('records', 0)} records, "
                  f"{info.get('bytes', 0) / 1e6:.1f} MB{', closed' if info.get('closed') else ', NOT closed'})",
                  file=self.out, flush=True)
        if not self.quiet and self.stop_reason != "start-up failure":
            for ln in self.summary():
                print(ln, file=self.out, flush=True)

    def _alive(self, name: str) -> bool:
        p = self.procs.get(name)
        return p is not None and p.is_alive()

    def _join(self, name: str, timeout: float = 5.0) -> None:
        p = self.procs.get(name)
        if p is None:
            return
        t_end = time.monotonic() + timeout
        while p.is_alive() and time.monotonic() < t_end:
            self._stop_watch(self._beat())
            p.join(0.02)
        if p.is_alive():
            p.kill()
            p.join(2)
            self._stop_fault(name, f"did not stop within {timeout:g} s (killed)", time.monotonic_ns(), None)
        self._stop_watch(time.monotonic_ns())

    def _stop_watch(self, now: int) -> None:
        """While stopping: a child that exits 0 or stops beating is doing what it was told (a clean
        stop is not a fault), but one that dies otherwise (a crash, a signal) is reported."""
        for name, p in list(self.procs.items()):
            if name in self.failed or name in self._stopped or p.is_alive():
                continue
            self._stopped.add(name)
            if p.exitcode not in (0, None):
                self._stop_fault(name, "process died", now, p.exitcode)

    def _stop_fault(self, name: str, what: str, now: int, exitcode) -> None:
        """A real fault while stopping: printed, in the summary, a ``fault`` event (the logger runs
        until FINAL); a dead impedance process during the damping phase hands damping to the backend."""
        self._stopped.add(name)
        if name in self.failed:
            return
        self.failed.add(name)
        detail = f" (exit code {exitcode})" if exitcode is not None else ""
        self._why[name] = f"{what}{detail}"
        self.faults.append((time.monotonic() - self.t_ready, f"the {name} {what}{detail} while stopping"))
        if name == "impedance" and self._ctl.get_int("shutdown") == L.DAMP:
            self._write_ctl(damp_override=1, override_since_ns=now)
        try:
            self.events.emit("fault", now, None, f"{name} {what} while stopping",
                             {"source": "supervisor", "process": name, "noticed_ns": now, "exit_code": exitcode,
                              "stopping": True, "code": what})
        except Exception:  # noqa: BLE001, S110 - the report must not stop the shutdown
            pass
        if not self.quiet and name in L.LOOPS:
            print(f"kpid: FAULT while stopping: the {name} {what}{detail}", file=self.out, flush=True)
        elif not self.quiet:
            print(f"kpid: the {name} process {what}{detail} while stopping", file=self.out, flush=True)

