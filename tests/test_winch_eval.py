"""The winch with the real pipeline: KPI completes four revolutions, KPI-fixed stalls.

The full comparison (10 trials of up to 65 s per controller) comes from ``kpid eval winch``;
this runs one whole KPI trial through ``Lockstep.run_trial`` (the same call ``kpid eval``
makes), and the first 10 s of the contract for KPI and KPI-fixed on one seed, where the rope
takes up the load and KPI-fixed's reference runs ahead until the hand reverses.
"""

from __future__ import annotations

import numpy as np
import pytest

from kpid.config import load_config
from kpid.runtime.lockstep import Lockstep
from kpid.sim.tasks import get_task

CFG = load_config()
SEED = 0
SECONDS = 10.0


def _turn(controller: str) -> tuple[dict, list[float]]:
    inst = get_task("winch").instance(SEED)
    ls = Lockstep(CFG, inst, controller)
    ls.kernel.begin_calibration()
    ls.step_to(int(ls.settle_s * 1e9))
    ls.kernel.submit(inst.contract(ls.backend))
    revs = []
    t = ls.settle_s
    while t < ls.settle_s + SECONDS:
        t += 0.5
        ls.step_to(int(t * 1e9))
        st = inst.status(ls.backend, t)
        revs.append(st.metrics["revolutions"])
        assert not st.failed, st.reason
    return inst.status(ls.backend, t).metrics, revs


@pytest.fixture(scope="module")
def kpi():
    return _turn("kpi")


@pytest.fixture(scope="module")
def kpi_fixed():
    return _turn("kpi_fixed")


def test_kpi_turns_the_crank_past_a_revolution_as_the_load_comes_on(kpi):
    metrics, revs = kpi
    assert revs[-1] >= 1.0
    assert metrics["load_height_m"] > 0.0  # the rope has taken the load off its support
    assert np.all(np.diff(revs) > -0.05)  # it never winds back


def test_kpi_fixed_stalls_where_kpi_keeps_turning(kpi, kpi_fixed):
    _, revs_kpi = kpi
    _, revs_fixed = kpi_fixed
    assert max(revs_fixed) < 0.7
    assert revs_kpi[-1] > max(revs_fixed) + 0.5


def test_kpi_completes_four_revolutions_in_a_whole_trial():
    """The issue's result on one seed: success (4 net revolutions with the grasp held) within the
    trial's time limit, through the stage revisions a Verifier would send."""
    inst = get_task("winch").instance(SEED)
    res = Lockstep(CFG, inst, "kpi").run_trial(SEED)
    assert res.success, res.reason
    assert res.metrics["max_revolutions"] >= 4.0
    assert res.metrics["grasp_attached"]
    assert res.sim_time_s < 1.0 + inst.duration_s
