"""``kpid eval TASK``: run a task's trials in the lockstep simulator with a controller.

Every trial is deterministic given ``--seed`` (trial i uses seed S + i): the task draws its
parameters (geometry error, resistance profile, masses) from it and the simulated robot its
noise. ``--json`` prints one JSON object with ``task``, ``controller``, ``success_rate``,
``mean_progress`` and a ``trials`` list (``success``, ``progress``, ``reason``,
``estimator_force_error_mean_n``, ``estimator_force_error_p95_n``, ``realtime_factor``, the
task's metrics such as the winch's ``revolutions``, and the trial's ``params``).
``--log FILE.mcap`` writes the run to MCAP (one file per trial when ``--trials`` > 1:
FILE-0.mcap, FILE-1.mcap, …). A progress line goes to stderr while it runs (with ``--jobs N``
> 1, one line per finished trial: the trials run in N worker processes, and since each is
deterministic in its seed the results are the same as a serial run's; ``--ray [ADDRESS]`` runs
them as Ray tasks, on a local Ray or a cluster, :mod:`kpid.commands.eval_ray`). Each trial also reports
``stages``: how many contracts it ran (the task's revisions after a stage ended short).

``--param NAME=VALUE`` (repeatable) fixes one of the task's trial parameters in every trial
instead of drawing it; ``NAME=LO:HI`` draws it in [LO, HI]; ``±LO:HI`` a signed magnitude; a
string a categorical one (:mod:`kpid.sim.tasks.params`). The other parameters keep the values
their seed gives them. A bad name or value exits 2 with the parameter, the value and what is
valid; a value outside the published range runs, with a warning on stderr and in the JSON
(``"warnings"``). The JSON reports ``"overrides"`` ({name: canonical text}, {} without any) and
each trial's ``params`` the values used. ``--list-params`` prints the table (name, published
range or choices, unit, bounds, doc; with ``--json`` as ``{"task", "params": [...]}``) and exits.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from kpid.commands._taskparams import add_param_arguments, list_params, resolve_overrides
from kpid.kernel.baselines import controller_names


def add_parser(sub: argparse._SubParsersAction) -> None:
    from kpid.sim.tasks import available_tasks

    p = sub.add_parser("eval", help="run a task's trials in the lockstep simulator with a controller")
    p.add_argument("task", choices=available_tasks(), help="task to run")
    p.add_argument("--controller", choices=controller_names(), default="kpi", help="arm controller (default kpi)")
    p.add_argument("--trials", type=int, default=1, help="number of trials (default 1)")
    p.add_argument("--seed", type=int, default=0, help="seed of the first trial (default 0)")
    p.add_argument("--config", help="configuration TOML (default: configs/sim.toml)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--log", metavar="FILE.mcap", help="write the run to MCAP")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument("--jobs", type=int, default=1, metavar="N",
                   help="run up to N trials at once in worker processes (default 1; results are the same, in seed order)")
    p.add_argument("--ray", nargs="?", const="local", metavar="ADDRESS",
                   help="run the trials as Ray tasks: on a local Ray (no ADDRESS) or an existing cluster at ADDRESS "
                        "(e.g. ray://head:10001 or auto); needs the cluster extra (pip install 'kpid[cluster]'), and kpid "
                        "installed on every node. Results are the same, in seed order")
    p.add_argument("--max-seconds", type=float, metavar="S",
                   help="cut each trial at S simulated seconds after its contract (default: the task's own limit)")
    add_param_arguments(p)
    p.set_defaults(run=run)


def _log_path(base: str, i: int, n: int) -> Path:
    p = Path(base)
    return p if n == 1 else p.with_name(f"{p.stem}-{i}{p.suffix or '.mcap'}")


def run_trial(cfg, task_name: str, controller: str, seed: int, log_path: Path | None = None, progress=None, rm=None,
              max_seconds: float | None = None, overrides: dict | None = None):
    """One trial; returns a :class:`kpid.runtime.lockstep.TrialResult`. ``overrides``: the task's
    parameters to fix or re-range ({name: value}, :meth:`kpid.sim.tasks.Task.instance`)."""
    import msgspec

    from kpid.log import McapLogWriter
    from kpid.runtime.lockstep import Lockstep
    from kpid.sim.tasks import get_task

    cfg = msgspec.structs.replace(cfg, sim=msgspec.structs.replace(cfg.sim, seed=seed))
    inst = get_task(task_name).instance(seed, overrides or None)
    if max_seconds is not None:
        inst.duration_s = min(inst.duration_s, float(max_seconds))
    log = None
    if log_path is not None:
        meta = {"task": task_name, "controller": controller, "seed": str(seed)}
        if overrides:
            meta["overrides"] = json.dumps(dict(overrides))
        log = McapLogWriter(log_path, metadata=meta)
    try:
        ls = Lockstep(cfg, inst, controller, rm=rm, log=log)
        res = ls.run_trial(seed, progress=progress)
        res.task = task_name
    finally:
        if log is not None:
            log.close()
    return res


def lockstep_realtime_factor(cfg, seconds: float) -> float:
    """Simulated seconds per wall second of a KPI winch trial with every loop running (no log)."""
    import time

    from kpid.runtime.lockstep import Lockstep
    from kpid.sim.tasks import get_task

    inst = get_task("winch").instance(0)
    ls = Lockstep(cfg, inst, "kpi")
    ls.kernel.estimator.begin_calibration()
    ls.step_to(int(ls.settle_s * 1e9))
    ls.kernel.submit(inst.contract(ls.backend))
    t0 = time.perf_counter()
    ls.step_to(int((ls.settle_s + seconds) * 1e9))
    return seconds / (time.perf_counter() - t0)


def run(args: argparse.Namespace) -> int:
    from kpid.config import load_config
    from kpid.robot_model import RobotModel

    if args.max_seconds is not None and not args.max_seconds > 0:
        print("kpid eval: --max-seconds must be positive", file=sys.stderr)
        return 2
    if args.jobs < 1:
        print("kpid eval: --jobs must be >= 1", file=sys.stderr)
        return 2
    if args.list_params:
        return list_params(args.task, args.json)
    checked = resolve_overrides("eval", args.task, args.param)
    if checked is None:
        return 2
    args.overrides, args.param_warnings = checked
    cfg = load_config(args.config)
    n = max(1, int(args.trials))
    if args.ray is not None:
        from kpid.commands import eval_ray

        results = eval_ray.run_trials(args, cfg, n)
        if results is None:
            return 2
    elif args.jobs > 1 and n > 1:
        results = _run_parallel(args, n)
    else:
        results = _run_serial(args, cfg, RobotModel.from_config(cfg), n)
    _report(args, results, n)
    return 0


def _trial_line(args, i: int, n: int, res) -> str:
    return (f"[{args.task} {args.controller}] trial {i + 1}/{n} seed {res.seed}: "
            f"{'success' if res.success else 'fail'} progress {res.progress:.2f} ({res.reason or 'ok'}) "
            f"{res.realtime_factor:.1f}x real time")


def _worker(job: tuple) -> tuple:
    """One trial in a worker process: (i, TrialResult)."""
    from kpid.config import load_config

    config, task, controller, seed, log_path, max_seconds, overrides, i = job
    return i, run_trial(load_config(config), task, controller, seed, log_path, None, max_seconds=max_seconds,
                        overrides=overrides)


def _run_parallel(args, n: int) -> list:
    """Trials in ``args.jobs`` worker processes (spawned: no state shared with this one); each trial
    is deterministic in its seed, so the results equal a serial run's."""
    import multiprocessing as mp

    jobs = [(args.config, args.task, args.controller, args.seed + i,
             str(_log_path(args.log, i, n)) if args.log else None, args.max_seconds, args.overrides, i) for i in range(n)]
    results: list = [None] * n
    with mp.get_context("spawn").Pool(min(args.jobs, n)) as pool:
        for i, res in pool.imap_unordered(_worker, jobs):
            res.task = args.task
            results[i] = res
            if not args.quiet:
                print(_trial_line(args, i, n, res), file=sys.stderr, flush=True)
    return results


def _run_serial(args, cfg, rm, n: int) -> list:
    tty = sys.stderr.isatty()
    results = []
    for i in range(n):
        seed = args.seed + i

        def progress(t, info, i=i):
            if args.quiet:
                return
            extra = " ".join(f"{k}={v:.2f}" if isinstance(v, float) else f"{k}={v}" for k, v in info.items()
                             if isinstance(v, (int, float)) and k in ("progress", "revolutions", "load_height_m", "grasp_force_n"))
            line = f"[{args.task} {args.controller}] trial {i + 1}/{n} t={t:5.1f}s {extra}"
            if tty:
                print("\r" + line.ljust(100), end="", file=sys.stderr, flush=True)
            elif int(t * 10) % 50 == 0:
                print(line, file=sys.stderr, flush=True)

        log_path = _log_path(args.log, i, n) if args.log else None
        res = run_trial(cfg, args.task, args.controller, seed, log_path, progress, rm=rm, max_seconds=args.max_seconds,
                        overrides=args.overrides)
        results.append(res)
        if not args.quiet:
            end = "\n" if tty else ""
            print(end + _trial_line(args, i, n, res), file=sys.stderr, flush=True)
    return results


def _report(args, results: list, n: int) -> None:
    ok = sum(r.success for r in results)
    out = {
        "task": args.task,
        "controller": args.controller,
        "trials_run": n,
        "success_rate": ok / n,
        "mean_progress": round(sum(r.progress for r in results) / n, 4),
        "overrides": dict(args.overrides),
        "trials": [r.to_dict() for r in results],
    }
    if args.param_warnings:
        out["warnings"] = list(args.param_warnings)
    if args.log:
        out["logs"] = [str(_log_path(args.log, i, n)) for i in range(n)]
    if args.json:
        print(json.dumps(out))
    else:
        print(f"{args.task} / {args.controller}: {ok}/{n} succeeded, mean progress {out['mean_progress']:.2f}")
        if args.overrides:
            print("  overrides: " + " ".join(f"{k}={v}" for k, v in args.overrides.items()))
        for r in results:
            d = r.to_dict()
            revs = f" revolutions {d['revolutions']:.2f}" if isinstance(d.get("revolutions"), (int, float)) else ""
            print(f"  seed {r.seed}: {'success' if r.success else 'fail':7} progress {r.progress:.2f}{revs}  "
                  f"est. force error mean {d['estimator_force_error_mean_n']} N p95 {d['estimator_force_error_p95_n']} N  "
                  f"{r.realtime_factor:.1f}x  {r.reason}")
