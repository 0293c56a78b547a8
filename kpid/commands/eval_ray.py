"""``kpid eval … --ray [ADDRESS]``: the trials as Ray tasks, on a local Ray or an existing cluster.

Each trial is one task running :func:`kpid.commands.eval.run_trial` with the configuration the
driver loaded (shipped as an object: the nodes need kpid and the G1 model at the same paths, not
the config file). A trial is deterministic in its seed, so the results are the same as a serial
run's, reported in seed order; a progress line per finished trial goes to stderr. ``ray`` is the
optional ``cluster`` extra (``pip install 'kpid[cluster]'``). Without ADDRESS a local Ray starts
with as many CPUs as the machine has (``RAY_NUM_CPUS`` overrides) and stops at the end; with one
(``auto``, ``ray://head:10001``) the driver joins that cluster and leaves it running.
"""

from __future__ import annotations

import os
import sys


def _trial(cfg, task: str, controller: str, seed: int, log_path, max_seconds, overrides):
    from kpid.commands.eval import run_trial

    return run_trial(cfg, task, controller, seed, log_path, None, max_seconds=max_seconds, overrides=overrides)


def run_trials(args, cfg, n: int) -> list | None:
    """The ``n`` trials of ``args`` as Ray tasks; None (after a message) when Ray is missing or unreachable."""
    try:
        import ray
    except ImportError:
        print("kpid eval: --ray needs Ray: pip install 'kpid[cluster]'", file=sys.stderr)
        return None
    from kpid.commands.eval import _log_path, _trial_line

    local = args.ray in (None, "", "local")
    started = False
    try:
        if not ray.is_initialized():
            if local:
                ncpu = int(os.environ.get("RAY_NUM_CPUS", "0")) or os.cpu_count() or 1
                ray.init(num_cpus=ncpu, include_dashboard=False, log_to_driver=False, configure_logging=False)
            else:
                ray.init(address=args.ray, log_to_driver=False, configure_logging=False)
            started = True
    except Exception as exc:  # noqa: BLE001 - ConnectionError, RuntimeError, …: Ray's own errors vary
        where = "a local Ray" if local else f"the Ray cluster at {args.ray!r}"
        print(f"kpid eval: --ray: cannot start or join {where}: {exc}", file=sys.stderr)
        return None
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(_trial)
        refs = [remote.remote(cfg, args.task, args.controller, args.seed + i,
                              str(_log_path(args.log, i, n)) if args.log else None, args.max_seconds, args.overrides)
                for i in range(n)]
        index = {r.hex(): i for i, r in enumerate(refs)}
        results: list = [None] * n
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                i = index[ref.hex()]
                res = ray.get(ref)
                res.task = args.task
                results[i] = res
                if not args.quiet:
                    print(_trial_line(args, i, n, res), file=sys.stderr, flush=True)
        return results
    finally:
        if started and local:
            ray.shutdown()
