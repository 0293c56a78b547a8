"""Issue 15 §1–§2: contracts cost a bounded time to compile, and absurd contracts are rejected.

§1: the waypoints core's nearest-point grid no longer grows with the path's duration (a 3600 s
path built 360,001 points in 3.6 s inside the 500 Hz tick). §2: the acceptance limits of
:mod:`kpid.wire.limits` reject, naming the field, what the robot cannot or must not do, while every
task's own contracts are still accepted.
"""

from __future__ import annotations

import time

import msgspec
import numpy as np

from kpid.kernel.motion.waypoints import GRID_MAX_POINTS, WaypointsCore
from kpid.kernel.plan import compile_contract
from kpid.wire import Contract

WPDOS = {"id": "wpdos", "motions": {"right": {"type": "waypoints", "frame": "pelvis", "waypoints": [
    {"pos_m": [0.3, -0.15, -0.1], "time_s": 1.0}, {"pos_m": [0.3, -0.15, -0.08], "time_s": 3600.0}]}}, "specs": []}


def _compile(d: dict):
    palms = {"right": (np.array([0.25, -0.2, -0.05]), np.eye(3)), "left": (np.array([0.25, 0.2, -0.05]), np.eye(3))}
    frames = {"world": (np.eye(3), np.zeros(3)), "pelvis": (np.eye(3), np.zeros(3))}
    return compile_contract(msgspec.convert(d, Contract), palms, frames, 0.0)


def test_waypoints_grid_is_bounded_whatever_the_duration():
    t0 = time.perf_counter()
    plan = _compile(WPDOS)  # bypasses validation: the core must stay cheap even so
    dt = time.perf_counter() - t0
    core = plan.cores["right"]
    assert len(core.grid_s_list) == GRID_MAX_POINTS
    assert dt < 0.5, f"compiled in {dt:.3f} s"  # was 3.6 s; ~2 ms on an idle machine
    # the coarse grid still finds the nearest point: the palm at the path's 1800 s point
    s = 1800.0
    assert abs(core.direction_phase(core.sample(s).pos, s) - s) < 1.0


def test_waypoints_grid_matches_sample():
    rng = np.random.default_rng(1)
    wps = [(rng.normal(size=3) * 0.2, None, t) for t in np.cumsum(rng.uniform(0.05, 3.0, 6))]
    c = WaypointsCore(np.zeros(3), np.eye(3), wps)
    ref = np.array([c.sample(float(x)).pos for x in c.grid_s_list])
    assert np.allclose(ref, c._grid_p, atol=1e-12, rtol=0)
