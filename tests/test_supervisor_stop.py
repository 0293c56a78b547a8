"""A clean stop is not a fault, a crash while stopping is (the supervisor, without starting processes)."""

from __future__ import annotations

import json
import os

import pytest

from kpid.config import load_config
from kpid.daemon import layout as L
from kpid.daemon.events import EventSink
from kpid.daemon.shm import Arena
from kpid.daemon.supervisor import Supervisor


class _Proc:
    """A child that has exited with ``exitcode`` (None: still running)."""

    def __init__(self, exitcode):
        self.exitcode = exitcode

    def is_alive(self) -> bool:
        return self.exitcode is None


@pytest.fixture
def sup(request):
    s = Supervisor(load_config(), config_path=None, overrides={}, quiet=True)
    s.arena = Arena.create(f"kpidtest-stop{request.node.name[-12:]}-{os.getpid()}", L.regions())
    s.sh = L.Shared(s.arena)
    s._ctl = s.sh.ctl.layout.record()
    s.events = EventSink(s.sh.events["supervisor"], s.sh.log["supervisor"])
    for n in L.LOOPS:
        s.sh.beat_row(n)[L.BEAT_READY] = 1
    yield s
    s.sh = None
    s.arena.close()


def _events(s) -> list[dict]:
    return [json.loads(p) for _, _, _, p in s.sh.events["supervisor"].pop_all()]


def test_a_loop_that_exits_0_after_the_stop_signal_is_not_a_fault(sup):
    """SIGTERM arrived while the check ran (or went to the whole process group): a loop that has
    already exited 0, or stopped beating, is stopping, not dead."""
    sup.procs = {n: _Proc(0) for n in L.LOOPS}
    sup.stop_reason = "SIGTERM"
    sup._check(10_000_000_000)
    assert sup.faults == [] and not sup.failed and sup._ctl.get_int("fault_active") == 0


def test_a_loop_that_crashes_after_the_stop_signal_is_still_a_fault(sup):
    sup.procs = {n: _Proc(0) for n in L.LOOPS}
    sup.procs["estimator"] = _Proc(-11)
    sup.stop_reason = "SIGTERM"
    sup._check(1_000_000)
    assert sup.failed == {"estimator"} and "exit code -11" in sup.faults[0][1]


def test_without_a_stop_a_loop_that_exits_0_is_a_fault_as_ever(sup):
    """A SIGTERM to one loop alone (the supervisor not stopping) stops that loop: a fault."""
    sup.procs = {n: _Proc(None) for n in L.LOOPS}
    sup.procs["adaptation"] = _Proc(0)
    sup._check(1_000_000)
    assert sup.failed == {"adaptation"} and "process died (exit code 0)" in sup.faults[0][1]


def test_while_stopping_exit_0_is_quiet_and_a_crash_is_reported_once_with_an_event(sup):
    sup.procs = {n: _Proc(0) for n in L.LOOPS}
    sup.procs.update(impedance=_Proc(None), gateway=_Proc(0), logger=_Proc(None))
    sup.stop_reason = "--duration 3 s"
    sup._write_ctl(shutdown=L.DAMP)
    sup._stop_watch(1_000_000)
    assert sup.faults == [] and _events(sup) == []
    sup.procs["impedance"] = _Proc(1)  # crashes while damping
    sup._stop_watch(2_000_000)
    sup._stop_watch(3_000_000)
    assert [t for _, t in sup.faults] == ["the impedance process died (exit code 1) while stopping"]
    ev = _events(sup)
    assert [(e["kind"], e["detail"]["process"], e["detail"]["stopping"], e["detail"]["exit_code"]) for e in ev] == [
        ("fault", "impedance", True, 1)]
    assert sup._ctl.get_int("damp_override") == 1
