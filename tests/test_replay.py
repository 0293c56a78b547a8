"""kpid replay: a recorded run's state and events go back out on Zenoh at their recorded pace,
and status says it is a replay."""

from __future__ import annotations

import json
import os
import queue
import socket

import pytest

from kpid.cli import main
from kpid.log import McapLogWriter
from kpid.replay import Replayer
from kpid.wire.keys import Keys
from kpid.zenoh_session import open_session, query

zenoh = pytest.importorskip("zenoh")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _log(path, n_states=50, period_ns=10_000_000):
    with McapLogWriter(path) as log:
        for k in range(n_states):
            t = 1_000_000_000 + k * period_ns
            log.write("/interaction_state", t, {"version": 1, "t_ns": t, "seq": k + 1,
                                                "mode": "active" if k >= 10 else "hold",
                                                "contract_id": "c-1" if k >= 10 else None})
            if k == 10:
                log.write("/events", t, {"version": 1, "kind": "applied", "t_ns": t, "contract_id": "c-1"})
        log.write("/lowstate", t, {"ignored": True})


class FakeClock:
    def __init__(self):
        self.t = 0
        self.slept = []

    def __call__(self):
        return self.t

    def sleep(self, s):
        self.slept.append(s)
        self.t += int(s * 1e9)


def test_replayer_publishes_in_order_at_the_recorded_pace_and_answers_status(tmp_path):
    """Every state and event comes out once, in order, spaced by the logged 10 ms / speed; status
    names the replay, its log and the last replayed mode and contract."""
    log = tmp_path / "run.mcap"
    _log(log)
    ep = f"tcp/127.0.0.1:{_free_port()}"
    from kpid.commands.replay import router_config

    router = zenoh.open(router_config([ep]))
    keys = Keys.for_robot(f"rp{os.getpid() % 100000}")
    client = open_session([ep])
    got: queue.Queue = queue.Queue()
    subs = [client.declare_subscriber(k, lambda s, k=k: got.put((k, json.loads(s.payload.to_bytes()))))
            for k in (keys.state, keys.events)]
    try:
        import time

        time.sleep(0.5)  # let the subscriptions propagate
        clock = FakeClock()
        rp = Replayer(router, keys, [log], speed=2.0, clock=clock, sleep=clock.sleep)
        counts = rp.play()
        assert counts == {"/interaction_state": 50, "/events": 1}
        assert sum(clock.slept) == pytest.approx(49 * 0.010 / 2.0, abs=1e-6)  # 2× real time
        msgs = []
        deadline = time.monotonic() + 5
        while len(msgs) < 51 and time.monotonic() < deadline:
            try:
                msgs.append(got.get(timeout=0.5))
            except queue.Empty:
                pass
        states = [m for k, m in msgs if k == keys.state]
        assert [m["seq"] for m in states] == list(range(1, 51))
        assert [m["kind"] for k, m in msgs if k == keys.events] == ["applied"]
        st = json.loads(query(client, keys.status, None, 3.0, [ep]))
        assert st["backend"] == "replay" and st["log_file"] == str(log)
        assert st["mode"] == "active" and st["contract_id"] == "c-1" and st["robot"] == keys.robot
        rp.close()
    finally:
        for s in subs:
            s.undeclare()
        client.close()
        router.close()


def test_replay_command_refuses_a_missing_log_and_a_negative_speed(tmp_path, capsys):
    assert main(["replay", str(tmp_path / "none.mcap")]) == 2
    assert "no such log file" in capsys.readouterr().err
    log = tmp_path / "run.mcap"
    _log(log, n_states=2)
    assert main(["replay", str(log), "--speed", "-1"]) == 2


def test_replay_command_plays_a_log_to_the_end(tmp_path, capsys):
    log = tmp_path / "run.mcap"
    _log(log, n_states=12)
    ep = f"tcp/127.0.0.1:{_free_port()}"
    assert main(["replay", str(log), "--listen", ep, "--speed", "0", "--robot", "rpcli"]) == 0
    assert "published 12 state and 1 event messages on kpi/rpcli" in capsys.readouterr().err
