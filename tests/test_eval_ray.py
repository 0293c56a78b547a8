"""``kpid eval --ray``: the trials as Ray tasks on a local Ray give the serial run's results, in
seed order (skipped without the ``cluster`` extra)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

pytest.importorskip("ray")


def _eval(*extra: str, env: dict | None = None) -> dict:
    cmd = [sys.executable, "-m", "kpid", "eval", "winch", "--trials", "2", "--seed", "5", "--max-seconds", "0.4",
           "--json", "--quiet", *extra]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env)
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout)


def test_ray_trials_equal_the_serial_ones_in_seed_order():
    env = {**os.environ, "RAY_NUM_CPUS": "2"}
    ray_run = _eval("--ray", env=env)
    serial = _eval()
    clock = ("realtime_factor", "wall_time_s")  # the only fields that depend on the machine, not the seed

    def strip(run):
        return [{k: v for k, v in t.items() if k not in clock} for t in run["trials"]]

    assert [t["seed"] for t in ray_run["trials"]] == [5, 6]
    assert strip(ray_run) == strip(serial)
    assert ray_run["success_rate"] == serial["success_rate"]


def test_an_unreachable_cluster_is_an_error_naming_it():
    cmd = [sys.executable, "-m", "kpid", "eval", "winch", "--trials", "1", "--max-seconds", "0.2", "--quiet",
           "--ray", "ray://127.0.0.1:1"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert out.returncode == 2 and "ray://127.0.0.1:1" in out.stderr, out.stderr[-2000:]
