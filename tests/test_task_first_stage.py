"""Each of issue 11's tasks with the real pipeline (KPI, the lockstep under the daemon's safety
rules, ``kpid eval``'s own trial function), cut short: the trial must get through its first stage.

The comparisons (20 trials per cell, four controllers) come from ``kpid eval`` (README); these
catch a task or a commander that no longer gets off the ground. The door's short KPI trial is in
``test_door_kpi.py``; the latch logic and the pen's contact logic have their own tests
(``test_door_scene.py``, ``test_writing_scene.py``).
"""

from __future__ import annotations

from kpid.commands.eval import run_trial
from kpid.config import load_config


def test_kpi_opens_the_drawer_seed_0_with_the_grasp_held_and_little_force_across_it():
    """Drawer, seed 0 (a whole trial: about 5 s): grasped from the start, broken away, opened to
    within 1 cm of its target with the grasp held, the force across the drawer far under the
    grasp's 80 N (the contract complies across the pull)."""
    res = run_trial(load_config(), "drawer", "kpi", 0)
    m = res.metrics
    assert not res.faults, res.faults
    assert res.success and m["stages_completed"] == 4, res.reason
    assert m["grasp_losses"] == 0 and 0.20 <= m["opening_m"] <= 0.31
    assert m["peak_lateral_force_n"] < 30.0


def test_kpi_puts_the_pen_on_the_board_and_writes_the_n_in_its_force_band():
    """Writing, seed 0, the N only (12 s): the tip on the board for 80 % of the pen-down time or more,
    the mean normal force near the band's 3-5 N, ink on 70 % of the N or more."""
    res = run_trial(load_config(), "writing", "kpi", 0, max_seconds=12.0)
    m = res.metrics
    assert not res.faults, res.faults
    assert m["stage"] >= 2, (m["stage"], res.reason)  # the N's contract went out and then the travel to the B
    assert m["writing_time_s"] > 2.0
    assert m["contact_lost_fraction"] < 0.2
    assert 2.5 < m["normal_force_mean_n"] < 6.0
    assert m["coverage_n"] > 0.7
