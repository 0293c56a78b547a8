"""Staleness on the simulated robot (kpid.daemon.simclock): the simulator's clock, not the wall clock;
the real G1's limits and wall-clock judgement unchanged."""

from __future__ import annotations

from kpid.config import load_config
from kpid.daemon.simclock import WAITED_LOOPS, BeatWatch, silent_reason, state_age_ns
from kpid.resources import configs_dir

MS = 1_000_000


def test_state_age_is_the_simulators_when_given_else_the_wall_clocks():
    """A state sampled at 1.000 s: 0.5 s old on a wall clock at 1.5 s, 2 ms old on a simulator at
    1.002 s (it was starved: the wall clock ran on, the physics did not); never negative."""
    assert state_age_ns(1500 * MS, 1000 * MS, None) == 500 * MS
    assert state_age_ns(1500 * MS, 1000 * MS, 1002 * MS) == 2 * MS
    assert state_age_ns(1500 * MS, 1000 * MS, 999 * MS) == 0


def test_the_simulator_holds_for_a_loop_that_fell_behind_it_and_runs_again_when_it_beats():
    """The estimator (5 ms period) has not beaten while the simulator ran 26 ms past its last beat
    (> 5 + 20 ms): hold for it; once it beats, run. A loop not yet ready, or wait 0, never holds."""
    w = BeatWatch(WAITED_LOOPS)
    periods = {"impedance": 2 * MS, "estimator": 5 * MS, "adaptation": 10 * MS}
    ready = dict.fromkeys(WAITED_LOOPS, True)
    w.see([1, 1, 1], sim_ns=1000 * MS, wall_ns=0)
    w.see([14, 1, 3], sim_ns=1026 * MS, wall_ns=26 * MS)
    assert w.holding(1026 * MS, periods, 20 * MS, ready) == "estimator"
    assert w.holding(1024 * MS, periods, 20 * MS, ready) is None
    assert w.holding(1026 * MS, periods, 20 * MS, {**ready, "estimator": False}) is None
    assert w.holding(1026 * MS, periods, 0, ready) is None
    w.see([15, 2, 3], sim_ns=1026 * MS, wall_ns=900 * MS)  # it ran again (late on the wall clock)
    assert w.holding(1026 * MS, periods, 20 * MS, ready) is None
    assert w.sim_silence_ns("estimator", 1026 * MS) == 0 and w.wall_silence_ns("adaptation", 900 * MS) == 874 * MS
    w.forget("estimator")  # a restarted process: no silence until it is seen again
    assert w.sim_silence_ns("estimator", 5000 * MS) == 0
    # restarting (not ready) for 2 s of simulated time, then ready: its silence counts from then
    w.see([20, 0, 4], sim_ns=3000 * MS, wall_ns=0, ready=[True, False, True])
    w.see([21, 0, 5], sim_ns=5000 * MS, wall_ns=0, ready=[True, False, True])
    assert w.sim_silence_ns("estimator", 5000 * MS) == 0
    w.see([22, 0, 6], sim_ns=5010 * MS, wall_ns=0, ready=[True, True, True])
    assert w.sim_silence_ns("estimator", 5030 * MS) == 20 * MS


def test_on_the_simulator_a_loop_is_silent_on_its_clock_or_when_hung():
    """Simulated robot: 2 s of wall clock without a beat while the simulator did not move is not
    silence; 110 ms of simulated time is (limit 100 ms); so is 3.1 s of wall clock (hung, limit 3 s)."""
    kw = dict(sim=True, stale_loop_s=0.1, hung_s=3.0)
    assert silent_reason("estimator", wall_silence_ns=2000 * MS, sim_silence_ns=5 * MS, **kw) is None
    r = silent_reason("estimator", wall_silence_ns=150 * MS, sim_silence_ns=110 * MS, **kw)
    assert r is not None and "simulated time" in r and "limit 100 ms" in r
    r = silent_reason("estimator", wall_silence_ns=3100 * MS, sim_silence_ns=0, **kw)
    assert r is not None and "hung" in r
    assert silent_reason("backend", wall_silence_ns=2900 * MS, sim_silence_ns=None, **kw) is None
    assert "hung" in silent_reason("backend", wall_silence_ns=3100 * MS, sim_silence_ns=None, **kw)


def test_the_real_g1_keeps_its_limits_and_its_wall_clock():
    """configs/g1.toml: the [safety] limits are what they were (stale LowState 50 ms, a silent loop
    100 ms, ...) and a loop is silent after 100 ms of wall clock whatever any simulator clock says."""
    cfg = load_config(configs_dir() / "g1.toml")
    s = cfg.safety
    assert cfg.backend == "g1"
    assert (s.stale_state_s, s.stale_loop_s, s.clamp_saturation_s, s.max_palm_speed_m_s, s.max_joint_speed_rad_s,
            s.max_wrench_n, s.damping_kd_nms_rad, s.motor_temp_warn_c) == (0.05, 0.1, 3.0, 1.5, 20.0, 150.0, 2.0, 90.0)
    kw = dict(sim=False, stale_loop_s=s.stale_loop_s, hung_s=cfg.sim.hung_s)
    assert silent_reason("impedance", wall_silence_ns=99 * MS, sim_silence_ns=0, **kw) is None
    r = silent_reason("impedance", wall_silence_ns=101 * MS, sim_silence_ns=0, **kw)
    assert r == "no heartbeat for 101 ms (limit 100 ms)"
    assert silent_reason("backend", wall_silence_ns=101 * MS, sim_silence_ns=None, **kw) is not None
