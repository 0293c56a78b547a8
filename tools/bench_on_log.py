"""kpid's per-step costs on recorded G1 states (issue 14 §5: kpid's side of the comparison with MCC).

``python tools/bench_on_log.py LOG.mcap [--max N] [--json]``

Reads the ``/lowstate`` records of a log (a daemon's, on the simulated or the real G1; JSON or CDR)
and, for each recorded state in order, times in this one process:

- the estimator step, with its own kinematics pass (what the 200 Hz estimator does per tick);
- the full control step: the kinematics pass and the impedance law for both palms, tracking the
  palms' poses of the first state (what the 500 Hz tick's kernel does).

It prints p50 / p99 / max in µs and the number of states. Run the other side (a controller's
public code on the same states, in one process) beside it, on the same machine, and compare the
medians measured in the same sitting: that ratio is the figure, not either absolute number.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np


def _stats(ns) -> dict:
    a = np.asarray(ns, dtype=float) / 1e3
    return {"p50": round(float(np.percentile(a, 50)), 2), "p99": round(float(np.percentile(a, 99)), 2),
            "max": round(float(a.max()), 2), "n": int(a.size)}


def load_states(path: str, limit: int | None) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, tuple]]:
    from kpid.log import read_log

    out = []
    for _t, _ts, r in read_log(path, ["/lowstate"]):
        if not isinstance(r, dict) or "q" not in r or "tau_est" not in r:
            continue
        q, dq, tau = (np.array(r.get(k) or [0.0] * 29, dtype=float) for k in ("q", "dq", "tau_est"))
        quat = tuple((r.get("imu") or {}).get("quat_wxyz") or (1.0, 0.0, 0.0, 0.0))
        if q.shape == (29,) and np.isfinite(q).all() and np.isfinite(dq).all() and np.isfinite(tau).all():
            out.append((q, dq, tau, quat))
        if limit and len(out) >= limit:
            break
    return out


def run(path: str, limit: int | None = None, config: str | None = None) -> dict:
    from kpid.config import load_config
    from kpid.kernel.estimator import WrenchEstimator
    from kpid.kernel.impedance import ImpedanceStep, theta_default
    from kpid.kernel.kinematics import Kinematics
    from kpid.kernel.types import HANDS, PalmTarget
    from kpid.robot_model import RobotModel

    states = load_states(path, limit)
    if not states:
        raise SystemExit(f"{path}: no /lowstate records with q, dq and tau_est")
    cfg = load_config(config)
    rm = RobotModel.from_config(cfg)
    arm = {h: np.asarray(rm.arm_motor_idx[h]) for h in HANDS}
    kin_e, kin_c = Kinematics(rm), Kinematics(rm)
    est = WrenchEstimator(cfg.estimator, joint_limits={
        h: (rm.q_lower_motor[arm[h]], rm.q_upper_motor[arm[h]]) for h in HANDS})
    step = ImpedanceStep(rm, cfg.impedance)
    q0, dq0, _, quat0 = states[0]
    k0 = kin_c.update(q0, dq0, quat0)
    target = {h: PalmTarget(pos=k0[h].pos.copy(), rot=k0[h].rot.copy()) for h in HANDS}
    theta = {h: theta_default(cfg.impedance) for h in HANDS}
    dt = 1.0 / cfg.rates.estimator_hz
    perf = time.perf_counter_ns
    te, tc = np.empty(len(states), dtype=np.int64), np.empty(len(states), dtype=np.int64)
    for i, (q, dq, tau, quat) in enumerate(states):
        t0 = perf()
        kin = kin_e.update(q, dq, quat)
        est.step(kin, {h: tau[arm[h]] for h in HANDS}, dt)
        t1 = perf()
        kin = kin_c.update(q, dq, quat)
        step.step(kin, target, theta)
        t2 = perf()
        te[i], tc[i] = t1 - t0, t2 - t1
    return {"log": path, "states": len(states), "estimator_step_us": _stats(te[50:] if len(te) > 100 else te),
            "control_step_us": _stats(tc[50:] if len(tc) > 100 else tc)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log")
    ap.add_argument("--max", type=int, default=20000, help="at most this many states (default 20000)")
    ap.add_argument("--config", help="kpid config (default configs/sim.toml)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    res = run(a.log, a.max, a.config)
    if a.json:
        print(json.dumps(res))
        return 0
    print(f"{res['log']}: {res['states']} recorded states")
    for k, label in (("estimator_step_us", "estimator step (with kinematics)"),
                     ("control_step_us", "control step (kinematics + impedance, both palms)")):
        s = res[k]
        print(f"  {label:50s} p50 {s['p50']:7.1f} µs  p99 {s['p99']:7.1f} µs  max {s['max']:7.1f} µs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
