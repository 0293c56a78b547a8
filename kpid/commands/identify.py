"""``kpid identify``: identify the wrench estimator's actuator parameters from measured data.

Runs a slow joint-space excitation of both arms (:mod:`kpid.ident.excitation`) on the robot,
records LowState, and fits the estimator's transmission-efficiency and friction model by least
squares against Pinocchio inverse dynamics (:mod:`kpid.ident`). Prints the identified
``[estimator]`` values as a TOML snippet to paste into the configuration (``-o OUT.toml`` also
writes it to a file) and the fit quality; ``--json`` prints one JSON object instead, with keys
``estimator`` (the identified values), ``fit`` (coefficients, per-joint friction per arm,
residuals, condition), ``residual_before_nm`` / ``residual_after_nm`` (fitted samples, previous
vs identified values), ``residual_all_samples_before_nm`` / ``_after_nm`` (standstill included),
``per_joint_efficiency`` (a diagnostic fit), ``eps_scan``, ``seconds``, ``n_records``,
``tracking_rms_rad``, ``min_speed_rad_s``, ``sim_seed``, ``toml``.

Backend: the embedded MuJoCo G1 (``--seed`` picks the simulated robot; use one that is not an
evaluation seed, e.g. the default 1000, so the identified numbers are not tuned to the robots
they are scored on). On a real G1 (``backend = "g1"``, ``[g1] dry_run = false``) the same
collector runs in real time through the G1 backend (``kpid.ident.identify.identify_on_g1``);
stand the robot with the arms free to move (nothing within reach) and confirm with ``--yes``.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("identify", help="identify the wrench estimator's actuator parameters from an arm excitation")
    p.add_argument("--config", help="configuration TOML (default: configs/sim.toml)")
    p.add_argument("--seconds", type=float, default=60.0, help="excitation length in seconds (default 60)")
    p.add_argument("--seed", type=int, default=1000,
                   help="simulated robot's seed (default 1000: not one of the evaluation seeds)")
    p.add_argument("-o", "--output", metavar="OUT.toml", help="also write the [estimator] snippet to this file")
    p.add_argument("--eps", choices=("auto", "keep", "best"), default="auto",
                   help="velocity_eps_rad_s: auto (default) keeps the configured value unless a scanned one fits "
                        "the slow and still samples >10%% better; keep; best")
    p.add_argument("--yes", action="store_true",
                   help="on a real G1 (backend g1): confirm the arms are clear to move through the excitation")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.set_defaults(run=run)


def _command_line(args: argparse.Namespace, backend: str = "mujoco") -> str:
    parts = ["kpid", "identify"] + (["--seed", str(args.seed)] if backend == "mujoco" else ["--yes"])
    parts += ["--seconds", f"{args.seconds:g}"]
    if args.config:
        parts += ["--config", args.config]
    if args.eps != "auto":
        parts += ["--eps", args.eps]
    return " ".join(shlex.quote(p) for p in parts)


def run(args: argparse.Namespace) -> int:
    from kpid.config import load_config
    from kpid.ident.identify import identify_in_sim, identify_on_g1
    from kpid.ident.report import estimator_toml, identification_dict

    cfg = load_config(args.config)
    if cfg.backend == "g1" and not args.yes:
        print("kpid identify: on a real G1 this moves both arms through a slow excitation (up to 1 rad/s, "
              f"{args.seconds:g} s plus a ramp-in). Stand the robot with the arms clear, then add --yes.",
              file=sys.stderr)
        return 2
    if not args.seconds > 0.0:
        print(f"kpid identify: --seconds must be > 0, got {args.seconds}", file=sys.stderr)
        return 2
    show = not (args.quiet or args.json) and sys.stderr.isatty()

    def progress(frac: float) -> None:
        if show:
            print(f"\rkpid identify: collecting {100 * frac:5.1f} %", end="", file=sys.stderr, flush=True)

    try:
        if cfg.backend == "g1":
            ident = identify_on_g1(cfg, seconds=args.seconds, progress=progress, eps=args.eps)
        else:
            ident = identify_in_sim(cfg, seconds=args.seconds, seed=args.seed, progress=progress, eps=args.eps)
    except ValueError as exc:
        print(f"\nkpid identify: {exc}" if show else f"kpid identify: {exc}", file=sys.stderr)
        return 1
    if show:
        print(file=sys.stderr)
    toml = estimator_toml(ident, _command_line(args, cfg.backend))
    if args.output:
        Path(args.output).write_text(toml)
    if args.json:
        out = identification_dict(ident)
        out["toml"] = toml
        print(json.dumps(out))
        return 0
    f = ident.fit
    print(toml, end="")
    print()
    print(f"# fit: a = {f.a:.4f}, b = {f.b:.4f} (eta_drive {f.efficiency_drive:.4f}, eta_back {f.efficiency_back:.4f}), "
          f"condition {f.condition:.2f}, {f.n_samples} joint samples, {ident.n_records} LowState samples "
          f"over {ident.seconds:.1f} s, tracking {ident.tracking_rms_rad * 1e3:.1f} mrad RMS")
    print(f"# residual (moving samples): {ident.residual_before_nm:.4f} -> {ident.residual_after_nm:.4f} N·m RMS; "
          f"all samples incl. standstill: {ident.residual_all_before_nm:.4f} -> {ident.residual_all_after_nm:.4f}")
    print("# per-joint efficiencies (diagnostic, not written): "
          + "; ".join(f"{h} drive " + " ".join(f"{x:.3f}" for x in ident.per_joint.efficiency_drive[h]) for h in ("left", "right")))
    print("# eps scan (all-samples residual): " + ", ".join(f"{k:g}: {v:.4f}" for k, v in sorted(ident.eps_scan.items())))
    if args.output:
        print(f"# written to {args.output}")
    return 0
