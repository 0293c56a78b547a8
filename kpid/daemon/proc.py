"""What every daemon child process shares: its spec, attaching the arena, heartbeat, stop rules.

A child is started by the supervisor (multiprocessing, ``forkserver`` start method) with a
picklable :class:`ChildSpec`, loads the configuration itself, attaches the shared memory, and
runs its loop until the supervisor's ``ctl.shutdown`` says stop, or the supervisor dies (seen
within a tick: a pidfd of it, the parent pid, and ``PR_SET_PDEATHSIG`` SIGTERM when the
forkserver parent goes with it) or stops beating for :data:`SUPERVISOR_SILENT_S` (then the child
stops on its own; the impedance process writes damping before it exits, the G1 backend stops). SIGINT is ignored (a terminal's Ctrl-C reaches the whole process group; the
supervisor handles it); SIGTERM to a child stops that child (and is a fault if it is a loop).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field

from kpid.daemon import layout as L
from kpid.daemon.rt import setup_process
from kpid.daemon.seqlock import Record
from kpid.daemon.shm import Arena

SUPERVISOR_SILENT_S = 2.0
#: Phase of each loop's releases within its period [ns] (backend 0: LowState is published at the
#: start of every 2 ms; the impedance tick follows 0.8 ms later, after the backend's ~0.45 ms step).
PHASE_NS = {"backend": 0, "impedance": 800_000, "estimator": 1_300_000, "adaptation": 1_700_000,
            "gateway": 300_000, "logger": 5_000_000}


@dataclass
class ChildSpec:
    """Everything a child needs (pickled to it)."""

    name: str
    shm_name: str
    config_path: str | None
    overrides: dict = field(default_factory=dict)
    demo: str | None = None
    demo_seed: int = 0
    demo_params: dict = field(default_factory=dict)  # the demo task's overrides {name: text} (kpid run --param)
    viewer: bool = False
    log_dir: str | None = None
    logging: bool = True
    auto_enable: bool = True
    model_label: str = "builtin:g1"
    metadata: dict = field(default_factory=dict)


class Child:
    """Base of the child processes (see the module docstring)."""

    name = "child"

    def __init__(self, spec: ChildSpec):
        from kpid.config import load_config

        self.spec = spec
        self.cfg = load_config(spec.config_path, overrides=spec.overrides or None)
        self.arena = Arena.attach(spec.shm_name, L.regions())
        self.sh = L.Shared(self.arena)
        self.beat = self.sh.beat_row(self.name)
        self.sup_beat = self.sh.beat_row("supervisor")
        self.ctl: Record = self.sh.ctl.local
        self.sh.ctl.read()
        self.epoch_ns = self.ctl.get_int("epoch_ns")
        self._term = False
        #: the monotonic clock [ns] (a test replaces it with its own)
        self.clock = time.monotonic_ns
        self.supervisor_died = False
        self._watch_supervisor(spec)
        self.beat[L.BEAT_PID] = __import__("os").getpid()
        self.beat[L.BEAT_STARTED_NS] = time.monotonic_ns()
        self.beat[L.BEAT_READY] = 0

    def _on_term(self, *_):
        self._term = True

    def _watch_supervisor(self, spec: ChildSpec) -> None:
        """Get ready to notice the supervisor's death at once (checked every tick by
        :meth:`supervisor_gone`): a pidfd of the supervisor (Linux ≥ 5.3; readable once it has
        exited, and immune to pid reuse) and, as a fallback, the parent pid now (a child's
        parent is the forkserver, which exits with the supervisor: the child is then re-parented)."""
        import os

        self._ppid0 = os.getppid()
        self._sup_poll = None
        try:
            pid = int((spec.metadata or {}).get("kpid_pid") or 0)
        except (TypeError, ValueError):
            pid = 0
        if pid <= 0 or not hasattr(os, "pidfd_open"):
            return
        try:
            import select

            fd = os.pidfd_open(pid)
            poll = select.poll()
            poll.register(fd, select.POLLIN)
            self._sup_fd, self._sup_poll = fd, poll
        except OSError:  # gone already (then the parent check sees it), or no pidfd support
            self._sup_poll = None

    def supervisor_gone(self) -> bool:
        """True once the supervisor process has exited (or this child was re-parented): a poll
        of its pidfd and a getppid(), about 2 µs a tick."""
        if self.supervisor_died:
            return True
        import os

        dead = os.getppid() != self._ppid0
        if not dead and self._sup_poll is not None:
            dead = bool(self._sup_poll.poll(0))
        if dead:
            self.supervisor_died = True
        return dead

    def realtime(self) -> None:
        """Apply [cpu] to this process; warnings go to the note slot (the supervisor prints them once)."""
        warnings = setup_process(self.name, self.cfg.cpu)
        self.beat[L.BEAT_RT_OK] = 0 if warnings else 1
        self.sh.notes[self.name].write(json.dumps({"warnings": warnings}).encode())

    def heartbeat(self, now_ns: int) -> None:
        b = self.beat
        b[L.BEAT_COUNT] += 1
        b[L.BEAT_NS] = now_ns

    def ready(self) -> None:
        """Set-up done, the loop starts: objects made so far leave the collector's generations
        (gc.freeze), so a full collection in the loop has only the loop's own garbage to scan."""
        import gc

        gc.collect()
        gc.freeze()
        self.beat[L.BEAT_NS] = time.monotonic_ns()
        self.beat[L.BEAT_READY] = 1

    def refresh_ctl(self) -> bool:
        return self.sh.ctl.read_new()

    def should_stop(self, now_ns: int, phase: int = L.STOP) -> bool:
        """True once the supervisor asked for ``phase`` (or later), or it stopped beating, or SIGTERM."""
        if self._term or self.ctl.get_int("shutdown") >= phase or self.supervisor_gone():
            return True
        last = int(self.sup_beat[L.BEAT_NS])
        return last > 0 and now_ns - last > SUPERVISOR_SILENT_S * 1e9

    def first_release(self, period_ns: int) -> int:
        """The loop's first release: on the daemon's common grid (epoch + k·period) plus this
        loop's phase (:data:`PHASE_NS`), so the impedance tick runs just after the backend has
        published a LowState and the two never start together on their shared core."""
        now = time.monotonic_ns()
        k = (now - self.epoch_ns) // period_ns + 2
        return self.epoch_ns + k * period_ns + PHASE_NS.get(self.name, 0) % period_ns

    def loop(self, period_ns: int, *, stop_phase: int = L.STOP, on_ready=None, on_ctl=None, miss_lock=None):
        """The timed loop of a loop process, as an iterator of release times.

        Marks the process ready (then calls ``on_ready()``), and per release on the daemon's grid
        (:meth:`first_release`) waits, reads the control slot (``on_ctl(now_ns, changed)`` if given),
        and yields ``now_ns`` until :meth:`should_stop` (``stop_phase``). When the caller comes back
        for the next release, the tick just run is timed (``sh.timing[name]``), a missed deadline
        is logged to the process's log ring (under ``miss_lock`` if given), and the heartbeat beats.
        """
        from kpid.daemon.logrec import push_miss
        from kpid.daemon.timing import LoopTimer

        self.ready()
        if on_ready is not None:
            on_ready()
        timer = LoopTimer(self.sh.timing[self.name], period_ns, t0_ns=self.first_release(period_ns))
        log = self.sh.log.get(self.name)
        while True:
            timer.wait()
            now = time.monotonic_ns()
            changed = self.refresh_ctl()
            if on_ctl is not None:
                on_ctl(now, changed)
            if self.should_stop(now, stop_phase):
                return
            yield now
            _, _, missed = timer.done()
            if missed and log is not None:
                if miss_lock is None:
                    push_miss(log, self.name, timer)
                else:
                    with miss_lock:
                        push_miss(log, self.name, timer)
            self.heartbeat(now)

    def t_kernel(self, now_ns: int) -> float:
        """Kernel time [s]: monotonic time since the daemon's epoch (the same in every process)."""
        return (now_ns - self.epoch_ns) * 1e-9

    def run(self) -> int:  # pragma: no cover - overridden
        raise NotImplementedError

    def close(self) -> None:
        fd = getattr(self, "_sup_fd", None)
        if fd is not None:
            import os

            self._sup_fd = self._sup_poll = None
            try:
                os.close(fd)
            except OSError:
                pass
        try:
            self.sh.close()
        except Exception:  # noqa: BLE001
            pass
