"""Mode and status requests served concurrently, and clean stops (issue 15 §6), end to end.

A daemon on loopback (tests/test_daemon.py's harness) takes floods of mode requests (every one
gets a ModeReply: the command's answer, or beyond the gateway's queue a refusal saying it is busy)
and of status requests from ten clients at once (all answered). Stops at the end of
``--duration`` and by SIGTERM (several times: a race would show) exit 0 with no fault printed or
logged; a loop that will not stop is still reported as a fault while stopping. Timeouts here only
catch hangs; the latency and throughput figures are tools/bench_requests.py's.
"""

from __future__ import annotations

import json
import os
import random
import signal
import sys
import threading
import time
from pathlib import Path

import pytest

zenoh = pytest.importorskip("zenoh")

sys.path.insert(0, str(Path(__file__).parent))
from test_daemon import Daemon

from kpid.daemon.gateway_proc import MODE_QUEUE_MAX

HANG_S = 120.0  # a reply that has not come by then is a hang


@pytest.fixture(scope="module")
def daemon(tmp_path_factory):
    d = Daemon(tmp_path_factory.mktemp("kpid-req"), f"t{os.getpid() % 100000}r")
    try:
        d.connect()
        d.ensure_hold()
        yield d
    finally:
        d.kill()


def _sessions(d: Daemon, n: int) -> list:
    conf = zenoh.Config.from_json5(
        f'{{mode: "client", connect: {{endpoints: ["tcp/127.0.0.1:{d.port}"]}}, scouting: {{multicast: {{enabled: false}}}}}}')
    return [zenoh.open(conf) for _ in range(n)]


def _flood_modes(d: Daemon, commands: list[str], n_sessions: int) -> list[dict]:
    """Send every command of ``commands`` at once (round robin over ``n_sessions`` sessions, none
    waiting for a reply); the replies (ModeReply dicts, or {"error": ...}) once all came."""
    sessions = _sessions(d, n_sessions)
    replies: list[dict] = []
    lock = threading.Lock()

    def on_reply(r):
        with lock:
            replies.append(json.loads(r.ok.payload.to_bytes()) if r.ok is not None
                           else {"error": r.err.payload.to_bytes().decode(errors="replace")})

    try:
        for i, cmd in enumerate(commands):
            sessions[i % n_sessions].get(f"{d.prefix}/mode/{cmd}", handler=on_reply, timeout=HANG_S)
        t_end = time.monotonic() + HANG_S
        while time.monotonic() < t_end:
            with lock:
                if len(replies) >= len(commands):
                    break
            time.sleep(0.05)
    finally:
        for s in sessions:
            s.close()
    return replies


def test_concurrent_mode_requests_each_get_the_answer_of_their_command(daemon):
    """50 ``hold`` at once while holding (below the queue's bound): each its own reply, ok, in hold,
    "already holding" (a run of identical commands is answered by repeating the command once)."""
    daemon.ensure_hold()
    replies = _flood_modes(daemon, ["hold"] * 50, 5)
    assert len(replies) == 50, replies
    assert all(r.get("ok") is True and r.get("mode") == "hold" for r in replies), replies
    assert {r.get("reason") for r in replies} == {"already holding"}


def test_mode_requests_beyond_the_queue_are_refused_saying_busy_and_the_rest_answered(daemon):
    """600 mode requests at once (hold and enable alternating, so no two in a row are alike): every
    one gets a ModeReply; those beyond the queue's bound are refused at once with "busy: N mode
    requests pending", the others are answered (ok, hold); the daemon is still in hold after."""
    daemon.ensure_hold()
    n = 600
    replies = _flood_modes(daemon, ["hold", "enable"] * (n // 2), 6)
    assert len(replies) == n, f"{len(replies)} replies of {n}"
    assert not [r for r in replies if "error" in r], [r for r in replies if "error" in r][:3]
    busy = [r for r in replies if r.get("ok") is False]
    ok = [r for r in replies if r.get("ok") is True]
    assert len(busy) + len(ok) == n
    assert busy, "no request was refused: the flood never filled the queue"
    assert all(r["reason"].startswith("busy: ") and "mode requests pending" in r["reason"]
               and f"at most {MODE_QUEUE_MAX}" in r["reason"] for r in busy), busy[:3]
    assert len(ok) >= MODE_QUEUE_MAX and all(r["mode"] == "hold" for r in ok), ok[:3]
    assert {r["reason"] for r in ok} <= {"already holding", "already enabled (hold)"}
    assert daemon.get("status")["mode"] == "hold"
    assert daemon.get("mode/hold")["ok"] is True  # the queue drained: a new request is served


def test_status_from_ten_concurrent_clients_is_all_answered(daemon):
    """Ten sessions asking ``status`` 20 times each, all at once: 200 Status replies."""
    sessions = _sessions(daemon, 10)
    got: list[dict] = []
    bad: list = []
    lock = threading.Lock()

    def poll(s):
        for _ in range(20):
            rs = list(s.get(f"{daemon.prefix}/status", timeout=HANG_S))
            with lock:
                if len(rs) != 1 or rs[0].ok is None:
                    bad.append(rs)
                else:
                    got.append(json.loads(rs[0].ok.payload.to_bytes()))

    try:
        th = [threading.Thread(target=poll, args=(s,)) for s in sessions]
        for t in th:
            t.start()
        for t in th:
            t.join(HANG_S * 2)
    finally:
        for s in sessions:
            s.close()
    assert not bad and len(got) == 200, (len(got), bad[:3])
    assert all(st["robot"] == daemon.robot and st["mode"] in ("hold", "fault") and "impedance" in st["loops"]
               for st in got)


def test_status_shows_a_mode_change_at_once_not_an_older_snapshot(daemon):
    """The status snapshot is shared between clients, but never older than the mode: stop, then
    status says idle; enable, then hold."""
    daemon.ensure_hold()
    for _ in range(3):
        daemon.get("status")  # a fresh snapshot in hold
        assert daemon.get("mode/stop")["mode"] == "idle"
        assert daemon.get("status")["mode"] == "idle"
        assert daemon.get("mode/enable")["mode"] == "hold"
        assert daemon.get("status")["mode"] == "hold"


# ----------------------------------------------------------------------------- clean stops


def _fault_events(d: Daemon) -> list[dict]:
    from kpid.log import read_log

    files = d.log_files()
    assert files, "no log written"
    return [r for _t, _ts, r in read_log([str(f) for f in files], topics=["/events"]) if r.get("kind") == "fault"]


def _assert_clean(d: Daemon, code: int) -> None:
    out = d.output()
    assert code == 0, out
    assert "FAULT" not in out, out
    assert "no faults in this run" in out, out
    assert _fault_events(d) == [], out


def test_the_end_of_duration_is_a_clean_stop(tmp_path):
    """``kpid run --duration 3``: exit 0, no FAULT printed, "no faults in this run", no fault event logged."""
    d = Daemon(tmp_path, f"t{os.getpid() % 100000}u", "--duration", "3")
    try:
        code = d.proc.wait(200)
        _assert_clean(d, code)
    finally:
        d.kill()


def test_sigterm_is_a_clean_stop_every_time(tmp_path):
    """SIGTERM at a random moment after start-up, two daemons in a row (tools/attack.py and the other
    stop tests add more): each exits 0 with no FAULT printed and no fault event logged (a
    shutdown-ordering race would show in one of them)."""
    for i in range(2):
        d = Daemon(tmp_path / str(i), f"t{os.getpid() % 100000}s{i}")
        try:
            d.connect()
            time.sleep(random.uniform(0.0, 1.5))
            d.session.close()
            d.session = None
            d.proc.send_signal(signal.SIGTERM)
            code = d.proc.wait(120)
            _assert_clean(d, code)
        finally:
            d.kill()


def test_a_loop_that_does_not_stop_is_still_a_fault_while_stopping(tmp_path):
    """SIGSTOP the estimator, then SIGTERM the daemon: the estimator cannot stop, the supervisor kills
    it after its join timeout and reports it ("FAULT while stopping", the summary, a fault event with
    ``detail.stopping``); the daemon still exits."""
    d = Daemon(tmp_path, f"t{os.getpid() % 100000}k")
    try:
        d.connect()
        d.session.close()
        d.session = None
        os.kill(d.child_pid("estimator"), signal.SIGSTOP)
        d.proc.send_signal(signal.SIGTERM)
        d.proc.wait(120)
        out = d.output()
        assert "FAULT while stopping: the estimator did not stop within" in out, out
        assert "1 fault(s) in this run" in out, out
        ev = _fault_events(d)
        assert [e["detail"]["process"] for e in ev] == ["estimator"], ev
        assert ev[0]["detail"]["stopping"] is True
    finally:
        d.kill()
