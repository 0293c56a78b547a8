"""The gateway's mode request queue (kpid.daemon.gateway_proc.ModeQueue), without a daemon: bounded,
in order, runs of one command taken together, refusals that say why, a close that hands back
what is left."""

from __future__ import annotations

import threading

import pytest

from kpid.daemon.gateway_proc import ModeQueue


def test_a_mode_queue_refuses_beyond_its_limit_naming_the_count_and_the_limit():
    q = ModeQueue(3)
    assert [q.offer("hold", i) for i in range(3)] == [None, None, None]
    why = q.offer("hold", 3)
    assert why is not None and why.startswith("busy: 3 mode requests pending") and "at most 3" in why
    assert q.refused == 1 and q.outstanding == 3


def test_taken_requests_count_against_the_limit_until_done():
    q = ModeQueue(2)
    q.offer("hold", "a")
    q.offer("enable", "b")
    assert q.next(0) == ("hold", "a")
    assert q.offer("stop", "c") is not None  # "a" is being executed: still pending
    q.done(1)
    assert q.offer("stop", "c") is None


def test_take_same_takes_only_the_run_of_the_same_command_at_the_front():
    q = ModeQueue(10)
    for cmd, item in (("hold", 1), ("hold", 2), ("hold", 3), ("enable", 4), ("hold", 5)):
        q.offer(cmd, item)
    assert q.next(0) == ("hold", 1)
    assert q.take_same("hold") == [2, 3]
    assert q.take_same("hold") == []  # "enable" is at the front now: order is kept
    assert q.next(0) == ("enable", 4)
    assert q.next(0) == ("hold", 5)
    assert q.next(0.01) is None  # empty: nothing within the timeout


def test_close_returns_what_is_queued_wakes_the_worker_and_refuses_as_stopping():
    q = ModeQueue(5)
    got = []
    t = threading.Thread(target=lambda: got.append(q.next()))
    t.start()
    t.join(0.05)
    assert t.is_alive()  # the worker waits for work
    q.offer("hold", "x")
    t.join(5)
    assert got == [("hold", "x")]
    q.offer("enable", "y")
    t = threading.Thread(target=lambda: got.append(q.next()))
    assert q.close() == ["y"]
    t.start()
    t.join(5)
    assert not t.is_alive() and got[-1] is None
    assert q.offer("hold", "z") == "daemon is stopping"


@pytest.mark.parametrize("limit", [0, -1])
def test_a_mode_queue_limit_below_one_is_refused_naming_it(limit):
    with pytest.raises(ValueError, match=f"limit {limit}"):
        ModeQueue(limit)
