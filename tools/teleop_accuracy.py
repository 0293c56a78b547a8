#!/usr/bin/env python3
"""Where the teleop keys put the hand, on the simulated G1 (the numbers in the README's "Teleop").

Runs ``kpid_client.teleop.Teleop`` (the keys, offsets, contract and 50 Hz stream of ``kpid
teleop``) against the lockstep simulator under the daemon's rules (kpid.sim.teleop), right hand
selected, and prints per press: the commanded offset, where the palm got 1 s and 3 s after the
last press (world frame, from the anchor), and the largest true contact force.

    python tools/teleop_accuracy.py                       # free space: ready pose, then ±3 cm on each axis
    python tools/teleop_accuracy.py --scene table         # pressing down on a rigid table: 3 cm, then 8 cm
    python tools/teleop_accuracy.py --as-reported         # the issue's set-up: compliant contract, no
                                                          # correction, no speed limit, from the hanging arm
    python tools/teleop_accuracy.py --json

``--contract compliant|tracking``, ``--no-correct``, ``--no-ready`` and ``--seed`` vary one thing.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO), str(REPO / "clients")]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("--scene", choices=["free", "table"], default="free")
    ap.add_argument("--contract", choices=["tracking", "compliant"], default=None)
    ap.add_argument("--no-correct", action="store_true", help="send the plain targets (no correction)")
    ap.add_argument("--no-ready", action="store_true", help="free space: stay at the hanging arm (no 'h' first)")
    ap.add_argument("--as-reported", action="store_true", help="the set-up of issue 12 (see above)")
    ap.add_argument("--keys", type=int, default=3, help="key presses per axis (1 cm each; default 3)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)

    from kpid_client.teleop import teleop_contract

    from kpid.config import load_config
    from kpid.sim.teleop import OnTable, Press, axis_presses, measure, summary
    from kpid.sim.trycontract import FreeSpace

    reported = args.as_reported
    requirement = args.contract or ("compliant" if reported else "tracking")
    contract = teleop_contract(requirement=requirement, force_limit_n=40.0 if reported else 10.0)
    opts = {"correct": not (args.no_correct or reported), "max_speed_m_s": None if reported else 0.1}
    if args.scene == "table":
        task = OnTable()
        presses = [Press("fff", 3.0, label="-z 3 cm (into the table)"), Press("fffff", 3.0, label="-z 8 cm"),
                   Press("0", 3.0, label="back to the anchor")]
    else:
        task = FreeSpace()
        ready = not (args.no_ready or reported)
        presses = ([Press("h", 5.0, label="ready pose")] if ready else []) + axis_presses(args.keys, 3.0)
    run = measure(load_config(), task, presses, contract=contract, seed=args.seed, teleop_options=opts)
    out = summary(run)
    out.update({"scene": args.scene, "contract_requirement": requirement,
                "force_limit_n": contract["specs"][0]["force_range"][1], **opts})
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"scene {args.scene}, contract {requirement} (band {out['force_limit_n']:g} N), "
          f"correction {'on' if opts['correct'] else 'off'}, seed {args.seed}; right hand, offsets from the anchor [cm]")
    print(f"{'press':<26} {'commanded':>20} {'after 1 s':>20} {'after 3 s':>20} {'error':>6} {'max |F| true':>13}")
    for r in out["rows"]:
        def v(x):
            return "(" + ", ".join(f"{a:+.2f}" for a in x) + ")"
        print(f"{r['press']:<26} {v(r['commanded_cm']):>20} {v(r['reached_1s_cm']):>20} {v(r['reached_cm']):>20} "
              f"{r['error_cm']:>6.2f} {r['max_force_n']:>11.1f} N")
    if run.faults:
        print(f"faults: {run.faults}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
