"""What the supervisor tells the user and the event stream about faults, without starting processes:
the progress line, one fault per process, the override's mode_changed, the end-of-run summary and
the exit status of a demo run."""

from __future__ import annotations

import json
import os

import pytest

from kpid.config import load_config
from kpid.daemon import layout as L
from kpid.daemon.events import EventSink
from kpid.daemon.seqlock import Record
from kpid.daemon.shm import Arena
from kpid.daemon.supervisor import Supervisor
from kpid.kernel.safety import Fault


@pytest.fixture
def sup(request):
    s = Supervisor(load_config(), config_path=None, overrides={}, demo="winch", quiet=True)
    s.arena = Arena.create(f"kpidtest-sup{request.node.name[-12:]}-{os.getpid()}", L.regions())
    s.sh = L.Shared(s.arena)
    s._ctl = s.sh.ctl.layout.record()  # noqa: SLF001
    s.events = EventSink(s.sh.events["supervisor"], s.sh.log["supervisor"])
    yield s
    s.sh = None
    s.arena.close()


def _imp(s, mode: str, **info) -> None:
    rec = Record(L.IMP)
    rec["mode"][0] = L.MODE_CODE[mode]
    s.sh.imp.write(rec)
    s.sh.imp_info.write(json.dumps({"mode": mode, **info}).encode())


def _events(s) -> list[dict]:
    return [json.loads(p) for _, _, _, p in s.sh.events["supervisor"].pop_all()]


def test_the_progress_line_names_the_contract_that_runs_and_a_fault_with_what_to_do(sup):
    """Another contract than the demo's runs: the line names it. In fault: ``FAULT: <reason>`` and
    ``kpid mode reset``."""
    _imp(sup, "active", contract_id="box-lift-1")
    line = sup.progress_line()
    assert "mode=active" in line and "contract=box-lift-1" in line and "FAULT" not in line
    _imp(sup, "fault", contract_id=None, fault_reason="LowState is 102.0 ms old (limit 100 ms)", faults=1)
    line = sup.progress_line()
    assert "mode=fault" in line and "FAULT: LowState is 102.0 ms old (limit 100 ms)" in line
    assert "kpid mode reset" in line


def test_each_process_fault_is_raised_with_its_bit_and_reason_and_ends_in_the_summary(sup):
    """Two loops silent at once: both bits and codes in ctl, both reasons in sup_info for the
    impedance process's events, both in the progress line and the summary; the demo run that ends
    in fault exits 1 (a run without a demo: 0)."""
    now = 5_000_000_000
    _imp(sup, "hold")
    sup._fault("estimator", "process silent", now, None, "no heartbeat for 180 ms of simulated time (limit 100 ms)")  # noqa: SLF001
    sup._fault("adaptation", "process silent", now, None, "no heartbeat for 170 ms of simulated time (limit 100 ms)")  # noqa: SLF001
    sup.sh.ctl.read()
    ctl = sup.sh.ctl.local
    e, a = L.PROCS.index("estimator"), L.PROCS.index("adaptation")
    assert ctl.get_int("fault_active") == 1 and ctl.get_int("fault_mask") == (1 << e) | (1 << a)
    assert int(ctl["fault_codes"][e]) == int(ctl["fault_codes"][a]) == int(Fault.PROCESS_SILENT)
    why = json.loads(sup.sh.sup_info.read_bytes()[1])["faults"]
    assert "180 ms" in why["estimator"] and "170 ms" in why["adaptation"]
    line = sup.progress_line()
    assert "FAULT: the adaptation process silent" in line and "the estimator process silent" in line
    sup.final_mode = sup._mode()  # noqa: SLF001
    text = "\n".join(sup.summary())
    assert "2 fault(s)" in text and "the estimator process silent (no heartbeat for 180 ms" in text
    assert sup.exit_code() == 1 and "exit status 1" in text
    sup.base_spec["demo"] = None
    assert sup.exit_code() == 0


def test_a_fault_the_impedance_process_reports_is_in_the_summary_once(sup):
    """An entry into fault reported by the impedance process (its ``faults`` count) is listed once;
    a clean run says so."""
    assert "no faults" in "\n".join(sup.summary())
    _imp(sup, "fault", fault_reason="a torque clamp saturated for more than 3 s (right_wrist_pitch)", faults=1)
    sup._poll_info()  # noqa: SLF001
    sup._poll_info()  # noqa: SLF001
    assert [t for _, t in sup.faults] == ["a torque clamp saturated for more than 3 s (right_wrist_pitch)"]


def test_a_dead_impedance_process_is_reported_with_the_mode_it_left(sup):
    """The impedance process died while holding: the supervisor's fault event, then ``mode_changed``
    from ``hold`` (never ``"?"``); had it been in fault already, no mode_changed at all."""
    now = 7_000_000_000
    _imp(sup, "hold")
    sup._fault("impedance", "process died", now, -9)  # noqa: SLF001
    b = Record(L.BACKEND)
    b["override_applied_ns"][0] = now + 1_000_000
    sup.sh.backend.write(b)
    sup._override_event(now + 2_000_000)  # noqa: SLF001
    ev = _events(sup)
    assert [e["kind"] for e in ev] == ["fault", "mode_changed"]
    assert ev[0]["detail"]["process"] == "impedance" and ev[0]["detail"]["latency_s"] == pytest.approx(0.001)
    assert ev[1]["detail"] == {"from": "hold", "to": "fault"}
    sup.failed.clear()
    _imp(sup, "fault")
    sup._fault("impedance", "process died", now, -9)  # noqa: SLF001
    sup._override_event(now + 2_000_000)  # noqa: SLF001
    assert [e["kind"] for e in _events(sup)] == ["fault"]
