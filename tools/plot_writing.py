"""Figure: the letters each controller wrote on the board, beside the nominal N and B (as the paper's).

Runs one writing trial per controller in the lockstep simulator (under the daemon's safety rules,
the same trial as ``kpid eval writing``) and draws the trace where the pen tip touched the board
(its strokes in the board's plane, cm, as the robot sees the board) over the dashed nominal
letters, with each trial's outcome, path error, coverage and normal force in the panel's title;
below each, the normal force over the writing time against the 3-5 N band.

    python tools/plot_writing.py [--seed 0] [--runs kpi kpi_fixed mcc joint_pd] [-o docs/figures/writing.png]

A run is a controller name, or ``kpi_planref`` (KPI with ``plane_channel=reference``: the
in-plane stiffness matched across controllers).
"""

from __future__ import annotations

import argparse
import sys
import textwrap
from pathlib import Path

import numpy as np

LABELS = {"kpi": "KPI", "kpi_fixed": "KPI-fixed", "mcc": "MCC*", "joint_pd": "joint PD",
          "kpi_planref": "KPI, in-plane stiffness matched"}


def record(run: str, seed: int) -> dict:
    import msgspec

    from kpid.config import load_config
    from kpid.runtime.lockstep import Lockstep
    from kpid.sim.tasks import get_task

    controller, overrides = (("kpi", {"plane_channel": "reference"}) if run == "kpi_planref" else (run, None))
    cfg = load_config()
    cfg = msgspec.structs.replace(cfg, sim=msgspec.structs.replace(cfg.sim, seed=seed))
    inst = get_task("writing").instance(seed, overrides)
    res = Lockstep(cfg, inst, controller).run_trial(seed)
    return {"trace": inst.trace, "res": res}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--runs", nargs="+", default=["kpi", "kpi_fixed", "mcc", "joint_pd"], choices=list(LABELS))
    ap.add_argument("-o", "--out", type=Path, default=Path("docs/figures/writing.png"))
    a = ap.parse_args()

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from kpid.sim.tasks.writing import FORCE_BAND_N, plot_writing

    recs = {}
    for r in a.runs:
        print(f"plot_writing: seed {a.seed} {r} ...", file=sys.stderr)
        recs[r] = record(r, a.seed)
    n = len(a.runs)
    fig, axes = plt.subplots(2, n, figsize=(4.2 * n, 6.6), gridspec_kw={"height_ratios": [2.2, 1.0]}, squeeze=False)
    lo, hi = FORCE_BAND_N
    for j, r in enumerate(a.runs):
        rec, ax, axf = recs[r], axes[0][j], axes[1][j]
        res, m = rec["res"], rec["res"].metrics
        plot_writing(ax, rec["trace"], label="written (tip on the board)")
        err = m.get("path_error_rms_m")
        head = f"{LABELS[r]}: {'success' if res.success else 'fail'}"
        detail = (f"RMS {1000 * err:.1f} mm, N {m.get('coverage_n', 0):.0%} / B {m.get('coverage_b', 0):.0%} inked"
                  if err is not None else "no ink")
        if not res.success and res.faults:
            detail += f"; fault: {res.faults[0]['code']}"
        ax.set_title(head + "\n" + "\n".join(textwrap.wrap(detail, 40)), fontsize=9)
        if j == 0:
            ax.legend(fontsize=7, loc="lower right")
        tr = rec["trace"]
        t, f = np.asarray(tr["t_s"]), np.asarray(tr["force_n"])
        axf.axhspan(lo, hi, color="tab:green", alpha=0.15, label=f"band {lo:g}-{hi:g} N")
        if len(t):
            gap = np.flatnonzero(np.diff(t) > 0.05) + 1  # no line across a pen-up
            t, f = np.insert(t, gap, np.nan), np.insert(f, gap, np.nan)
            axf.plot(t, f, lw=0.8, color="tab:blue", label="normal force (true)")
        axf.set_xlabel("t [s]")
        if j == 0:
            axf.set_ylabel("pen normal force [N]")
            axf.legend(fontsize=7, loc="upper right")
        fm = m.get("normal_force_mean_n")
        cl = m.get("contact_lost_fraction")
        axf.set_title(f"pen down: mean {fm:.1f} N, contact lost {cl:.0%}" if fm is not None and cl is not None else "no contact",
                      fontsize=8)
    fig.suptitle(f"writing, seed {a.seed}: the letters N and B on the board (dashed: nominal)", fontsize=10)
    fig.tight_layout()
    a.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(a.out, dpi=110)
    print(f"plot_writing: wrote {a.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
