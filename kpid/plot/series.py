"""Time series read out of one kpid MCAP log, as numpy arrays (one pass over the file)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from kpid.log import read_log

_TOPICS = ("/reference/left", "/reference/right", "/theta", "/wrench_estimate", "/wrench_ground_truth",
           "/adaptation", "/contract")


@dataclass
class LogSeries:
    """The streams the plots need, per hand where it applies. Times in s from the log's start."""

    path: Path
    metadata: dict = field(default_factory=dict)
    ref_t: dict = field(default_factory=dict)  # hand -> (n,)
    palm: dict = field(default_factory=dict)  # hand -> (n, 3) measured palm position [m]
    conditioned: dict = field(default_factory=dict)  # hand -> (n, 3) conditioned reference
    nominal: dict = field(default_factory=dict)  # hand -> (n, 3) nominal reference
    rho: dict = field(default_factory=dict)  # hand -> (n,)
    theta_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    wrench_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    wrench_est: dict = field(default_factory=dict)  # hand -> (n, 6)
    wrench_true: dict = field(default_factory=dict)  # hand -> (n, 6)
    adapt_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    specs: list = field(default_factory=list)  # per spec: dict(name, hand, requirement, f_min, f_max, force (n,), stiffness (n,))
    contract_id: str = ""

    def hands_moving(self) -> list[str]:
        """Hands whose nominal reference moved more than 1 cm, the most moving first (at least one)."""
        span = {h: float(np.ptp(p, axis=0).max()) for h, p in self.nominal.items() if len(p)}
        out = sorted((h for h, v in span.items() if v > 0.01), key=lambda h: -span[h])
        return out or sorted(span, key=lambda h: -span[h])[:1]


def load_series(path: str | Path | list) -> LogSeries:
    """Read the plotted streams of one log, or of a rotated log's parts given in order."""
    parts = [Path(p) for p in path] if isinstance(path, (list, tuple)) else [Path(path)]
    path = parts if len(parts) > 1 else parts[0]
    s = LogSeries(path=parts[0])
    refs: dict[str, list] = {"left": [], "right": []}
    theta, west, wtrue, adapt = [], [], [], []
    t0 = None
    for topic, t_ns, msg in read_log([str(p) for p in parts], _TOPICS):
        t0 = t_ns if t0 is None else t0
        t = (t_ns - t0) * 1e-9
        if topic.startswith("/reference/"):
            if "palm_pos_m" in msg:
                refs[msg["hand"]].append((t, msg["palm_pos_m"], msg["pos_m"], msg.get("nominal_pos_m") or msg["pos_m"]))
        elif topic == "/theta":
            theta.append((t, msg["left"]["rho"], msg["right"]["rho"]))
        elif topic == "/wrench_estimate":
            west.append((t, msg["left"], msg["right"]))
        elif topic == "/wrench_ground_truth":
            wtrue.append((t, msg["left"], msg["right"]))
        elif topic == "/adaptation":
            adapt.append((t, msg["specs"]))
        elif topic == "/contract":
            s.contract_id = msg.get("id", "")
    for h, rows in refs.items():
        if rows:
            s.ref_t[h] = np.array([r[0] for r in rows])
            s.palm[h] = np.array([r[1] for r in rows], dtype=float)
            s.conditioned[h] = np.array([r[2] for r in rows], dtype=float)
            s.nominal[h] = np.array([r[3] for r in rows], dtype=float)
    if theta:
        s.theta_t = np.array([r[0] for r in theta])
        s.rho = {"left": np.array([r[1] for r in theta], dtype=float), "right": np.array([r[2] for r in theta], dtype=float)}
    if west:
        s.wrench_t = np.array([r[0] for r in west])
        s.wrench_est = {h: np.array([r[1 + i] for r in west], dtype=float) for i, h in enumerate(("left", "right"))}
    if wtrue and west:
        # the lockstep logs both at 200 Hz; the daemon logs ground truth at 100 Hz: put it on the
        # estimate's times (linear interpolation, each component)
        tt = np.array([r[0] for r in wtrue])
        s.wrench_true = {}
        for i, h in enumerate(("left", "right")):
            w = np.array([r[1 + i] for r in wtrue], dtype=float)
            if len(tt) == len(s.wrench_t) and np.array_equal(tt, s.wrench_t):
                s.wrench_true[h] = w
            else:
                s.wrench_true[h] = np.column_stack([np.interp(s.wrench_t, tt, w[:, j]) for j in range(w.shape[1])])
    if adapt:
        s.adapt_t = np.array([r[0] for r in adapt])
        n = max(len(r[1]) for r in adapt)
        for i in range(n):
            rows = [next((x for x in r[1] if x["index"] == i), None) for r in adapt]
            first = next(x for x in rows if x is not None)
            s.specs.append({
                "name": first["name"], "hand": first["hand"], "requirement": first["requirement"],
                "space": first["space"], "f_min": first["f_min"], "f_max": first["f_max"],
                "force": np.array([np.nan if x is None or x["force_measured"] is None else x["force_measured"] for x in rows]),
                "stiffness": np.array([np.nan if x is None or x["stiffness"] is None else x["stiffness"] for x in rows]),
            })
    return s
