"""Synthetic kpid logs for the plot tests: records shaped as the daemon and the lockstep write them
(kpid.runtime.records), with contracts, holds, faults and gaps placed where a test wants them."""

from __future__ import annotations

import math
from pathlib import Path

from kpid.log import McapLogWriter

MS = 1_000_000
HANDS = ("left", "right")

WINCH_SPECS = [  # (name, hand, requirement, space, f_min, f_max, kind)
    ("crank_tangent", "right", "tracking", "translational", None, None, "tangent"),
    ("crank_radial_axial", "right", "constrained", "translational", None, 25.0, "tangent_normal"),
    ("wrist_x", "right", "compliant", "rotational", None, None, "axis"),
]
BOX_SPECS = [
    ("left_squeeze", "left", "constrained", "translational", 25.0, 40.0, "axis"),
    ("right_squeeze", "right", "constrained", "translational", 25.0, 40.0, "axis"),
    ("right_target", "right", "constrained", "translational", 5.0, 5.0, "axis"),
]


def contract_msg(cid: str, specs: list) -> dict:
    out = []
    for name, hand, req, space, lo, hi, kind in specs:
        d = {"kind": kind} if kind in ("tangent", "tangent_normal") else {"kind": kind, "axis": [0, 1, 0], "frame": "pelvis"}
        out.append({"name": name, "hand": hand, "direction": d, "requirement": req, "force_range": [lo, hi],
                    "channels": ["gain"], "space": space, "stiffness": None})
    return {"version": 1, "id": cid, "description": None,
            "motions": {"left": {"type": "line", "offset_m": [0.0, 0.05, 0.0], "duration_s": 1.0},
                        "right": {"type": "circle", "centre_m": [0.2, -0.2, 0.1], "axis": [0, 1, 0],
                                  "revolutions": 1, "rate_rad_s": 1.0, "frame": "pelvis"}},
            "specs": out, "duration_s": None, "timeout_s": None}


def event(kind: str, t_ns: int, cid: str | None, reason: str = "", **detail) -> dict:
    return {"version": 1, "kind": kind, "t_ns": t_ns, "contract_id": cid, "reason": reason, "detail": detail, "errors": []}


def _adapt(t_ns: int, specs: list, k: float, f: float) -> dict:
    return {"t_ns": t_ns, "solver": "daqp", "status": "ok", "solve_time_ns": 1000, "specs": [
        {"index": i, "name": name, "hand": hand, "space": space, "requirement": req, "force_measured": f + i,
         "force_predicted": f + i, "f_min": lo, "f_max": hi, "band_held": True, "unattainable": False,
         "stiffness": k if space == "translational" else 3.0, "reason": None}
        for i, (name, hand, req, space, lo, hi, _kind) in enumerate(specs)]}


def _theta(rho: float) -> dict:
    k = [[300.0 if i == j else 0.0 for j in range(6)] for i in range(6)]
    return {h: {"stiffness": k, "damping": k, "rho": rho, "feedforward": [0.0] * 6} for h in HANDS}


def _ref(hand: str, t: float, cid: str | None, moving: bool) -> dict:
    base = [0.25, 0.2 if hand == "left" else -0.2, 0.1]
    if moving and hand == "right":
        a = t
        nom = [0.2 + 0.1 * math.cos(a), -0.2, 0.1 + 0.1 * math.sin(a)]
        cond = [0.2 + 0.1 * math.cos(0.8 * a), -0.2, 0.1 + 0.1 * math.sin(0.8 * a)]
    elif moving:
        nom = cond = [base[0], base[1] + 0.05 * min(t, 1.0), base[2]]
    else:
        nom = cond = base
    palm = [c - 0.01 for c in cond]
    return {"hand": hand, "pos_m": cond, "quat_wxyz": [1, 0, 0, 0], "twist": [0.0] * 6, "phase": t, "rho": 1.0,
            "nominal_pos_m": nom, "nominal_quat_wxyz": [1, 0, 0, 0], "motion": "circle", "contract_id": cid,
            "palm_pos_m": palm}


def write_run(path: Path, plan: list[tuple[float, float, str | None, list | None]], *, faults: tuple = (),
              metadata: dict | None = None, ground_truth: bool = True, stale_adaptation_in_hold: bool = True) -> Path:
    """A run of consecutive segments ``(t0, t1, contract_id or None = hold, specs)`` at 100 Hz
    (reference, θ, wrench and adaptation records), ``faults`` = ((t_s, reason), ...) events.
    In a hold after a contract, /adaptation keeps the last contract's specs (as the lockstep does)
    unless ``stale_adaptation_in_hold`` is False."""
    with McapLogWriter(path, metadata=metadata or {"command": "test"}) as log:
        log.write("/events", 2 * MS, event("mode_changed", 2 * MS, None, "start-up", **{"from": "idle", "to": "hold"}))
        last_specs = None
        for t0, t1, cid, specs in plan:
            if cid is not None:
                t_ns = round(t0 * 1e9)
                log.write("/contract", t_ns, contract_msg(cid, specs))
                log.write("/events", t_ns, event("applied", t_ns, cid, "contract running"))
            n = round((t1 - t0) * 100)
            for k in range(n):
                t_ns = round((t0 + k * 0.01) * 1e9)
                t = t_ns * 1e-9
                for h in HANDS:
                    log.write(f"/reference/{h}", t_ns, _ref(h, t - t0, cid, cid is not None))
                log.write("/theta", t_ns, _theta(0.8 if cid else 1.0))
                log.write("/wrench_estimate", t_ns, {h: [1.0, 2.0, 3.0, 0, 0, 0] for h in HANDS})
                if ground_truth:
                    log.write("/wrench_ground_truth", t_ns, {h: [1.5, 2.0, 3.0, 0, 0, 0] for h in HANDS})
                use = specs if cid is not None else (last_specs if stale_adaptation_in_hold else None)
                if use:
                    log.write("/adaptation", t_ns, _adapt(t_ns, use, 500.0 if cid else 999.0, 10.0 if cid else 77.0))
            if cid is not None:
                t_ns = round(t1 * 1e9)
                log.write("/events", t_ns, event("completed", t_ns, cid, "motions ended"))
                last_specs = specs
        for t_s, reason in faults:
            t_ns = round(t_s * 1e9)
            log.write("/events", t_ns, event("fault", t_ns, None, reason, code="stale state"))
    return path
