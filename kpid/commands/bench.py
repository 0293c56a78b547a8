"""``kpid bench``: per-step cost of the kernel's loops, measured here and now.

Impedance (both palms; the kinematics pass it needs is timed beside it, and the two together
as ``impedance_tick_us``), estimator (both palms, including its own kinematics pass) and
adaptation (six specs over two palms through the QP, and a single constrained gain-only
spec through the closed form), each over ``--steps`` calls with inputs that change every
call. Prints median, p99 and p99.9 in µs; ``--json`` prints one JSON object with keys
``impedance_step_us``, ``estimator_step_us``, ``adaptation_step_us`` and
``adaptation_closed_form_step_us`` (and ``kinematics_step_us``, ``impedance_tick_us``), each
holding ``p50``, ``p99``, ``p999``, and ``lockstep_realtime_factor``: simulated seconds per wall
second of a KPI winch trial with every loop running in the lockstep simulator.

These are worst-case figures on a shared machine: the host may stall the CPU for
milliseconds, which shows in p99.9. Run on an idle machine for comparable numbers.
"""

from __future__ import annotations

import argparse
import gc
import json
import time

import numpy as np

from kpid.kernel.types import HANDS, PalmTarget


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="measure per-step cost of impedance, estimator and adaptation")
    p.add_argument("--steps", type=int, default=10_000, help="steps per measurement (default 10000)")
    p.add_argument("--config", help="configuration TOML (default: configs/sim.toml)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--lockstep-seconds", type=float, default=5.0,
                   help="time a lockstep KPI winch run of this many simulated seconds with every loop "
                        "(lockstep_realtime_factor; default 5, 0 = skip)")
    p.set_defaults(run=run)


def _stats(ns: list[int] | np.ndarray) -> dict[str, float]:
    a = np.asarray(ns, dtype=float) / 1e3
    return {
        "p50": round(float(np.percentile(a, 50)), 2),
        "p99": round(float(np.percentile(a, 99)), 2),
        "p999": round(float(np.percentile(a, 99.9)), 2),
        "max": round(float(a.max()), 2),
        "n": int(a.size),
    }


def _arm_states(rm, n: int, rng) -> tuple[np.ndarray, np.ndarray]:
    from kpid.kernel.impedance import ImpedanceParams

    p = ImpedanceParams()
    q0 = np.zeros(29)
    q0[rm.arm_motor_idx["left"]] = p.posture_q_rad.left
    q0[rm.arm_motor_idx["right"]] = p.posture_q_rad.right
    return q0 + rng.normal(scale=0.05, size=(n, 29)), rng.normal(scale=0.3, size=(n, 29))


def bench_impedance(cfg, rm, n: int, rng) -> tuple[dict, dict, dict]:
    """(impedance step alone, kinematics pass alone, the two together: the 500 Hz tick's kernel work)."""
    from kpid.kernel.impedance import ImpedanceStep, theta_default
    from kpid.kernel.kinematics import Kinematics
    from kpid.kernel.so3 import exp_so3

    qs, dqs = _arm_states(rm, n, rng)
    quat = (0.995, 0.02, 0.05, 0.08)
    kin_obj = Kinematics(rm)
    step = ImpedanceStep(rm, cfg.impedance)
    kin = kin_obj.update(qs[0], dqs[0], quat)
    target = {h: PalmTarget(pos=kin[h].pos + [0.02, 0.0, 0.01], rot=exp_so3([0.05, 0.1, 0.0]) @ kin[h].rot) for h in HANDS}
    theta = {h: theta_default(cfg.impedance) for h in HANDS}
    perf = time.perf_counter_ns
    tk = np.empty(n, dtype=np.int64)
    ti = np.empty(n, dtype=np.int64)
    for i in range(n):
        t0 = perf()
        kin = kin_obj.update(qs[i], dqs[i], quat)
        t1 = perf()
        step.step(kin, target, theta)
        ti[i] = perf() - t1
        tk[i] = t1 - t0
    return _stats(ti), _stats(tk), _stats(ti + tk)


def bench_estimator(cfg, rm, n: int, rng) -> dict:
    from kpid.kernel.estimator import WrenchEstimator
    from kpid.kernel.kinematics import Kinematics

    qs, dqs = _arm_states(rm, n, rng)
    quat = (0.995, 0.02, 0.05, 0.08)
    kin_obj = Kinematics(rm)
    est = WrenchEstimator(cfg.estimator, joint_limits={
        h: (rm.q_lower_motor[rm.arm_motor_idx[h]], rm.q_upper_motor[rm.arm_motor_idx[h]]) for h in ("left", "right")})
    taus = rng.normal(size=(n, 2, 7))
    perf = time.perf_counter_ns
    ts = np.empty(n, dtype=np.int64)
    for i in range(n):
        t0 = perf()
        kin = kin_obj.update(qs[i], dqs[i], quat)
        est.step(kin, {"left": taus[i, 0], "right": taus[i, 1]}, 1.0 / cfg.rates.estimator_hz)
        ts[i] = perf() - t0
    return _stats(ts)


def bench_adaptation(cfg, n: int, case, seed: int) -> dict:
    from kpid.kernel.adaptation import AdaptationStep
    from kpid.kernel.adaptation.bench import _motion
    from kpid.kernel.types import ResolvedSpec

    specs, bases = case()
    ad = AdaptationStep(cfg.impedance, cfg.adaptation)
    ad.start(specs)
    res = [ResolvedSpec(s, B) for s, B in zip(specs, bases)]
    rng = np.random.default_rng(seed)
    motions = [{h: _motion(rng) for h in HANDS} for _ in range(64)]
    perf = time.perf_counter_ns
    for k in range(50):  # warm-up
        ad.step(res, motions[k % 64])
    ts = np.empty(n, dtype=np.int64)
    statuses: dict[str, int] = {}
    for k in range(n):
        t0 = perf()
        out = ad.step(res, motions[k % 64])
        ts[k] = perf() - t0
        statuses[out.status] = statuses.get(out.status, 0) + 1
    out = _stats(ts)
    out["statuses"] = statuses
    return out


def run(args: argparse.Namespace) -> int:
    from kpid.config import load_config
    from kpid.kernel.adaptation.bench import single_case, six_spec_case
    from kpid.robot_model import RobotModel

    cfg = load_config(args.config)
    rm = RobotModel.from_config(cfg)
    n = max(100, int(args.steps))
    rng = np.random.default_rng(0)
    gc.collect()
    gc.disable()  # the loops allocate little; keep the collector's pauses out of the figures
    try:
        imp, kin, tick = bench_impedance(cfg, rm, n, rng)
        result = {
            "impedance_step_us": imp,
            "kinematics_step_us": kin,
            "impedance_tick_us": tick,
            "estimator_step_us": bench_estimator(cfg, rm, n, rng),
            "adaptation_step_us": bench_adaptation(cfg, n, six_spec_case, 1),
            "adaptation_closed_form_step_us": bench_adaptation(cfg, n, single_case, 2),
        }
    finally:
        gc.enable()
    if args.lockstep_seconds > 0:
        from kpid.commands.eval import lockstep_realtime_factor

        result["lockstep_realtime_factor"] = round(lockstep_realtime_factor(cfg, args.lockstep_seconds), 2)
    if args.json:
        print(json.dumps(result))
        return 0
    rows = [
        ("impedance step (both palms)", "impedance_step_us", "≤ 100"),
        ("kinematics pass (both palms, pinocchio)", "kinematics_step_us", ""),
        ("500 Hz tick: kinematics + impedance", "impedance_tick_us", ""),
        ("estimator (both palms, incl. kinematics)", "estimator_step_us", "≤ 100"),
        ("adaptation (6 specs, 2 palms, QP)", "adaptation_step_us", "≤ 300"),
        ("adaptation (1 spec, closed form)", "adaptation_closed_form_step_us", "≤ 300"),
    ]
    print(f"{'step':<44} {'p50 µs':>8} {'p99 µs':>8} {'p99.9 µs':>9} {'target p99':>11}   n")
    for label, key, target in rows:
        s = result[key]
        print(f"{label:<44} {s['p50']:>8.1f} {s['p99']:>8.1f} {s['p999']:>9.1f} {target:>11}   {s['n']}")
    if "lockstep_realtime_factor" in result:
        print(f"lockstep winch run: {result['lockstep_realtime_factor']:.2f}x real time")
    return 0
