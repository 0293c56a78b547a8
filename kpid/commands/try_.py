"""``kpid try CONTRACT.json``: run a contract in the lockstep simulator before it goes near a robot.

``kpid try CONTRACT.json [--task TASK [--param NAME=VALUE ...] | --scene empty] [--seed S] [--seconds S] [--json] [--log F.mcap] [--plot DIR]``

The contract gets the daemon's acceptance checks, then runs on the simulated G1 under the
daemon's mode-and-safety machine (every ``[safety]`` limit; completion, timeout and stall as on
the robot): in free space (``--scene empty``, the default) or in a task's scene with that task's
set-up for ``--seed`` (objects placed, grasps made; ``--task winch``; ``--param`` fixes one of its
trial parameters, as in ``kpid eval``). Prints whether it was
accepted (every problem otherwise), applied, completed or stalled, any fault, per spec the
estimated force against its band, the path error, the peak joint torques and speeds.
``--json`` prints one object (keys ``accepted``, ``errors``, ``applied``, ``completed``,
``stalled``, ``faults``, ``outcome``, ``specs``, ``path_error_m``, ``peak_torque_nm``,
``peak_joint_speed_rad_s``, ``peak_palm_speed_m_s``, ``peak_motor_temp_c``, ``task_status``, ``events``, …).

Exit status: 0 = accepted, applied, and completed (or still running at ``--seconds``) without a
fault or a timeout; 1 = rejected, not applied, faulted or timed out; 2 = bad options.
"""

from __future__ import annotations

import argparse
import json
import sys

from kpid.commands._taskparams import add_param_arguments


def add_parser(sub: argparse._SubParsersAction) -> None:
    from kpid.runtime.kernel import CONTROLLERS
    from kpid.sim.tasks import available_tasks

    p = sub.add_parser("try", help="run a contract in the simulator under the daemon's rules and report it",
                       description="Run a contract in the lockstep simulator, with the daemon's acceptance "
                                   "checks and safety machine.")
    p.add_argument("file", metavar="CONTRACT.json", help="contract JSON file, or - to read it from stdin")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--task", choices=available_tasks(), help="run in this task's scene, with its set-up (grasps)")
    where.add_argument("--scene", choices=["empty"], default="empty", help="empty: the robot in free space (default)")
    p.add_argument("--seed", type=int, default=0, help="seed of the simulated robot and of the task's set-up (default 0)")
    p.add_argument("--seconds", type=float, metavar="S",
                   help="run S simulated seconds after the contract is applied (default: until it completes, "
                        "its duration or timeout, or 3x its nominal time + 5 s; 5 s for open-ended ones)")
    p.add_argument("--controller", choices=CONTROLLERS, default="kpi", help="arm controller (default kpi)")
    p.add_argument("--config", help="configuration TOML (default: configs/sim.toml)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--log", metavar="F.mcap", help="write the run to MCAP")
    p.add_argument("--plot", metavar="DIR", help="write the run's figures (kpid plot) into DIR")
    add_param_arguments(p, list_params=False)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    import os
    import tempfile
    from pathlib import Path

    from kpid.commands.send import read_input
    from kpid.config import load_config
    from kpid.sim.trycontract import format_report, try_contract

    if args.seconds is not None and not args.seconds > 0:
        print("kpid try: --seconds must be positive", file=sys.stderr)
        return 2
    if args.seed < 0:
        print("kpid try: --seed must be >= 0", file=sys.stderr)
        return 2
    params: dict = {}
    if args.param:
        if not args.task:
            print("kpid try: --param sets a task's parameter: give --task TASK", file=sys.stderr)
            return 2
        from kpid.commands._taskparams import resolve_overrides

        checked = resolve_overrides("try", args.task, args.param)
        if checked is None:
            return 2
        params = checked[0]
    data = read_input(args.file)
    cfg = load_config(args.config)
    log_path = args.log
    tmp = None
    if args.plot and not log_path:
        tmp = tempfile.TemporaryDirectory(prefix="kpid-try-")
        log_path = os.path.join(tmp.name, "try.mcap")
    log = None
    if log_path:
        from kpid.log import McapLogWriter

        log = McapLogWriter(Path(log_path), metadata={"command": "try", "scene": args.task or args.scene,
                                                      "seed": str(args.seed), "controller": args.controller})
    try:
        rep = try_contract(cfg, data, task=args.task, seed=args.seed, seconds=args.seconds, controller=args.controller,
                           log=log, params=params)
    finally:
        if log is not None:
            log.close()
    code = 0 if rep.ok else 1
    if args.json:
        out = rep.to_dict()
        if args.log:
            out["log"] = args.log
        print(json.dumps(out))
    else:
        for line in format_report(rep):
            print(line)
        if args.log:
            print(f"log {args.log}")
    if args.plot and rep.accepted:  # not applied (a fault in the hold before it): the hold is plotted
        from kpid.commands.run import _plot

        if _plot([log_path], args.plot, prog="kpid try: --plot") != 0:
            code = 1
    if tmp is not None:
        tmp.cleanup()
    return code
