"""Compile cost of contracts (issue 15 §1): worst and median ``compile_contract`` time per contract.

``compile_contract`` runs in the daemon's gateway (``kpid.daemon.offloop_compile``; the impedance
tick only restores the plan, ``tools/bench_apply.py`` measures that tick) and in the lockstep's
control tick; its cost must be bounded whatever the contract says. This tool compiles a set of
contracts many times each from a fixed palm pose and prints, per contract, the median and worst
wall time [ms] and the size of the waypoints cores' nearest-point grid:

- ``wpdos``: the issue's 3600 s two-waypoint path (compiled *without* validation: the acceptance
  limits now reject it, but the core's construction must stay bounded even so);
- ``wp_slow``: waypoints at 1e-3 m/s (the slowest accepted speed; compiled without validation too);
- ``wp_2m_s``: a 2 m/s 5-waypoint path; ``wp_256``: 256 waypoints (the most accepted) over 510 s; ``circle``: a 0.1 m circle, 2 turns;
- every task's contracts for seed 0 (winch, box_lift, box_transport, door's first, drawer, writing).

Usage: ``python tools/bench_compile.py [--repeat N]``. Timings depend on the machine's load.
"""

from __future__ import annotations

import argparse
import statistics
import time

import msgspec
import numpy as np


def _palms():
    return {"right": (np.array([0.25, -0.20, -0.05]), np.eye(3)), "left": (np.array([0.25, 0.20, -0.05]), np.eye(3))}


def _frames():
    return {"world": (np.eye(3), np.zeros(3)), "pelvis": (np.eye(3), np.zeros(3))}


def synthetic():
    from kpid.wire import Contract

    wpdos = {"id": "wpdos", "motions": {"right": {"type": "waypoints", "frame": "pelvis", "waypoints": [
        {"pos_m": [0.3, -0.15, -0.1], "time_s": 1.0}, {"pos_m": [0.3, -0.15, -0.08], "time_s": 3600.0}]}}, "specs": []}
    slow = {"id": "wp_slow", "motions": {"right": {"type": "waypoints", "frame": "pelvis", "waypoints": [
        {"pos_m": [0.3, -0.15, -0.1], "speed_m_s": 1e-3}, {"pos_m": [0.3, -0.15, 0.2], "speed_m_s": 1e-3}]}}, "specs": []}
    fast = {"id": "wp_2m_s", "motions": {"right": {"type": "waypoints", "frame": "pelvis", "waypoints": [
        {"pos_m": p, "speed_m_s": 2.0} for p in
        ([0.35, -0.2, 0.0], [0.35, -0.3, 0.1], [0.25, -0.3, 0.2], [0.3, -0.1, 0.1], [0.35, -0.2, 0.0])]}}, "specs": []}
    circle = {"id": "circle", "motions": {"right": {"type": "circle", "frame": "pelvis", "centre_m": [0.25, -0.2, 0.05],
              "axis": [1.0, 0.0, 0.0], "revolutions": 2.0, "rate_rad_s": 1.0}}, "specs": []}
    rng = np.random.default_rng(0)
    many = {"id": "wp_256", "motions": {"right": {"type": "waypoints", "frame": "pelvis", "waypoints": [
        {"pos_m": [0.3 + 0.05 * float(rng.uniform(-1, 1)), -0.2 + 0.05 * float(rng.uniform(-1, 1)), 0.0],
         "time_s": 0.5 + 2.0 * k} for k in range(256)]}}, "specs": []}
    return [msgspec.convert(d, Contract) for d in (wpdos, slow, fast, many, circle)]


def task_contracts(seed: int = 0):
    from kpid.backend.mujoco_backend import MujocoBackend
    from kpid.config import load_config
    from kpid.sim.tasks import available_tasks, get_task

    cfg = load_config()
    out = []
    for name in available_tasks():
        inst = get_task(name).instance(seed)
        be = MujocoBackend(cfg.model_path(), cfg.sim, scene=inst.scene_path, palms=dict(cfg.model.palms))
        be.reset(q_motor_init=inst.initial_q_motor())
        inst.setup(be)
        out.append(inst.contract(be))
        for t in (4.0, 7.5, 13.0, 22.0):
            try:
                c = inst.revise(be, t)
            except Exception:  # noqa: BLE001 - a stage that needs the physics' state: skip it
                c = None
            if c is not None and c.id not in {x.id for x in out}:
                out.append(c)
    return out


def grid_size(plan) -> int:
    n = 0
    for core in plan.cores.values():
        n += len(getattr(core, "grid_s_list", ()))
    return n


def main(argv=None) -> int:
    from kpid.kernel.plan import compile_contract

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=20, help="compiles per contract (default 20)")
    ap.add_argument("--no-tasks", action="store_true", help="only the synthetic contracts")
    a = ap.parse_args(argv)
    contracts = synthetic() + ([] if a.no_tasks else task_contracts())
    allt: list[float] = []
    print(f"{'contract':32s} {'median ms':>10s} {'worst ms':>10s} {'grid pts':>9s}")
    for c in contracts:
        ts = []
        plan = None
        for _ in range(a.repeat):
            t0 = time.perf_counter()
            plan = compile_contract(c, _palms(), _frames(), 0.0)
            ts.append((time.perf_counter() - t0) * 1e3)
        allt += ts
        print(f"{c.id[:32]:32s} {statistics.median(ts):10.2f} {max(ts):10.2f} {grid_size(plan):9d}")
    print(f"{'all (' + str(len(contracts)) + ' contracts)':32s} {statistics.median(allt):10.2f} {max(allt):10.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
