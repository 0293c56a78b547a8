"""``kpid run``: the daemon (see :mod:`kpid.daemon`).

``kpid run [--config FILE] [--robot NAME] [--demo TASK [--param NAME=VALUE ...]] [--viewer] [--duration S]`` starts the
embedded MuJoCo G1 (or the configured backend) with the 500/200/100 Hz loops, the Zenoh API
under ``kpi/<robot>/`` and the MCAP log, prints where Zenoh listens and where the log goes,
then a progress line (mode, the contract that runs, phase/progress, winch revolutions, the
simulator's lag when it is behind, ``FAULT: <reason>`` and what to do). SIGTERM or Ctrl-C (or
the end of ``--duration``) damps the arms, closes the log, prints a summary (every fault, the
demo's outcome) and exits 0 — 1 when a ``--demo`` run ended in fault. ``--log-dir`` is created
when it does not exist. ``--param`` fixes one of the demo task's trial parameters, as in
``kpid eval`` (:mod:`kpid.sim.tasks.params`).
"""

from __future__ import annotations

import argparse
import os
import sys

from kpid.commands._taskparams import add_param_arguments


def add_parser(sub: argparse._SubParsersAction) -> None:
    from kpid.sim.tasks import available_tasks

    p = sub.add_parser("run", help="run the daemon (MuJoCo G1 by default)",
                       description="Run kpid: loops, Zenoh API kpi/<robot>/..., MCAP log.")
    p.add_argument("--config", help="configuration TOML (default: configs/sim.toml)")
    p.add_argument("--robot", help="robot name: the Zenoh prefix kpi/<robot> (default: from the config, g1)")
    p.add_argument("--demo", choices=available_tasks(), help="start with a demo task: its scene, its set-up, and its contract "
                   "once the arms hold")
    p.add_argument("--seed", type=int, default=0, help="seed of the demo task (default 0)")
    add_param_arguments(p, list_params=False)
    p.add_argument("--viewer", action="store_true", help="open MuJoCo's viewer (needs a display)")
    p.add_argument("--duration", type=float, metavar="S", help="run S seconds, then stop cleanly")
    p.add_argument("--log-dir", help="write the MCAP log here, a folder made if need be (default: [logging].dir of the config)")
    p.add_argument("--no-log", action="store_true", help="no MCAP log")
    p.add_argument("--no-enable", action="store_true", help="stay idle until mode/enable (default: hold at start)")
    p.add_argument("--quiet", action="store_true", help="no banner and no progress line")
    p.add_argument("--plot", metavar="DIR", help="when the daemon stops, write the run's figures (kpid plot) into DIR")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from kpid.config import load_config
    from kpid.daemon.supervisor import DaemonError, Supervisor

    overrides = {"robot": args.robot} if args.robot else {}
    cfg = load_config(args.config, overrides=overrides or None)
    from kpid.zenoh_session import read_zenoh_config

    read_zenoh_config(cfg.zenoh_config_path(), "router")  # a bad Zenoh file or a missing certificate: stop here
    if cfg.backend == "g1":
        if args.demo or args.viewer:
            print("kpid run: --demo and --viewer need the simulated robot (backend = \"mujoco\"); this config "
                  "drives a real G1 (backend = \"g1\")", file=sys.stderr)
            return 2
        import importlib.util

        if importlib.util.find_spec("cyclonedds") is None:
            print("kpid run: backend \"g1\" needs Cyclone DDS: pip install 'kpid[g1]'", file=sys.stderr)
            return 2
    if args.viewer and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        print("kpid run: --viewer needs a display (DISPLAY or WAYLAND_DISPLAY is not set)", file=sys.stderr)
        return 2
    if args.demo:
        try:
            from kpid.sim.tasks import get_task

            get_task(args.demo)
        except ImportError as exc:
            print(f"kpid run: demo {args.demo!r} is not available ({exc})", file=sys.stderr)
            return 2
    demo_params: dict = {}
    if args.param:
        if not args.demo:
            print("kpid run: --param sets a demo task's parameter: give --demo TASK", file=sys.stderr)
            return 2
        from kpid.commands._taskparams import resolve_overrides

        checked = resolve_overrides("run", args.demo, args.param)
        if checked is None:
            return 2
        demo_params = checked[0]
    if args.duration is not None and not args.duration > 0:
        print("kpid run: --duration must be positive", file=sys.stderr)
        return 2
    if args.log_dir and not args.no_log:
        if os.path.exists(args.log_dir) and not os.path.isdir(args.log_dir):
            print(f"kpid run: --log-dir {args.log_dir!r} exists and is not a directory", file=sys.stderr)
            return 2
        try:
            os.makedirs(args.log_dir, exist_ok=True)  # a folder that does not exist yet is made
        except OSError as exc:
            print(f"kpid run: --log-dir {args.log_dir!r}: cannot create it ({exc.strerror or exc})", file=sys.stderr)
            return 2
    if not args.log_dir and cfg.logging.enabled and not args.no_log:
        os.makedirs(cfg.log_dir(), exist_ok=True)
    sup = Supervisor(cfg, config_path=args.config, overrides=overrides, demo=args.demo, demo_seed=args.seed,
                     demo_params=demo_params,
                     viewer=args.viewer, duration_s=args.duration, log_dir=args.log_dir, logging=not args.no_log,
                     auto_enable=not args.no_enable, quiet=args.quiet)
    sup.install_signals()
    try:
        sup.start()
    except DaemonError as exc:
        sup.stop_reason = "start-up failure"
        sup.shutdown()
        print(f"kpid run: {exc}", file=sys.stderr)
        return 1
    except BaseException:
        sup.stop_reason = "start-up failure"
        sup.shutdown()
        raise
    code = sup.run()  # 1: the demo ended in fault (the summary says so)
    if args.plot:  # a run that ended in a fault has figures too: they show the fault
        plotted = _plot(getattr(sup, "log_files", []), args.plot)
        code = code or plotted
    return code


def _plot(files: list[str], out: str, prog: str = "kpid run: --plot") -> int:
    """The figures of the run's log (its rotated parts in order), as ``kpid plot`` writes them;
    what the log lacks is said on stderr. 1 when no figure could be written."""
    from kpid.commands.plot import plot_files
    from kpid.errors import KpidError

    if not files:
        print(f"{prog}: no log was written (logging off?)", file=sys.stderr)
        return 1
    try:
        _, wrote = plot_files(list(files), out, "run", prog=prog)
    except KpidError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 1
    return 0 if wrote else 1
