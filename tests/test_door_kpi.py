"""A short KPI trial on the door: the lockstep simulator with kpid's kernel (controller ``kpi``)
runs the commander's first contract (the approach) and the hand closes on the lever.

The whole trial (about 42 s simulated, 30-50 s of wall time) is left to ``kpid eval door``; this
runs its first 4.5 s after the first contract: the approach (3 s), the settle before the next
stage (0.5 s) and the start of the unlatch stage."""

from __future__ import annotations

from kpid.commands.eval import run_trial
from kpid.config import load_config


def test_a_short_kpi_trial_grasps_the_lever_and_starts_the_unlatch():
    res = run_trial(load_config(), "door", "kpi", 0, max_seconds=4.5)
    m = res.metrics
    assert not res.faults and res.mode_at_end != "fault", res.faults
    assert m["grasped"] and m["grasp_attached"] and not m["grasp_lost"], res.reason
    assert m["stages"] >= 2 and res.progress >= 0.2  # the unlatch contract was sent after the grasp
    assert m["door_robot_contact_max_n"] < 20.0 and not m["frame_contact"]
