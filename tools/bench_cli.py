"""Wall time of the client commands against a running daemon: ``kpid status``, ``state``, ``send``, ``mode``.

Starts ``kpid run`` (the simulated G1, the shipped sim.toml with a free port, no log, its own
robot name), waits until it holds, then runs each command ``--rounds`` times as a user would
(a fresh ``python -m kpid …`` process each time, with ``--config`` pointing at that daemon's
config), timing each from spawn to exit. Prints per command the median, min and max [s]
against the 0.3 s target, the wall time of ``python -c "import kpid.config"`` and of a bare
``python -c pass`` (the interpreter's own start), and the machine's load average: on a
shared machine every figure moves with the load, so read them with it.

Python caches compiled modules (``__pycache__``) as an ordinary install does; a machine that
sets ``PYTHONDONTWRITEBYTECODE`` (this project's development VMs do) compiles every module from
source at every command, which ``--no-bytecode`` reproduces.

    python tools/bench_cli.py [--rounds 10] [--no-bytecode] [--json OUT.json]

A benchmark, not a test: nothing here asserts a time.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_daemon import free_port, make_config  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
TARGET_S = 0.3


ENV = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (str(REPO), os.environ.get("PYTHONPATH", "")) if p)}
ENV.pop("PYTHONDONTWRITEBYTECODE", None)  # as an ordinary install runs (main() puts it back for --no-bytecode)


def timed(cmd: list[str], cwd: Path) -> tuple[float, int, str]:
    """(wall time [s], exit status, last line of output) of one run of ``cmd`` (this checkout's kpid)."""
    t0 = time.perf_counter()
    p = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, env=ENV, check=False)
    text = (p.stdout + p.stderr).strip()
    return time.perf_counter() - t0, p.returncode, text.splitlines()[-1] if text else ""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=10)
    ap.add_argument("--json", help="also write the figures to this JSON file")
    ap.add_argument("--no-bytecode", action="store_true", help="PYTHONDONTWRITEBYTECODE=1: compile every module at every run")
    args = ap.parse_args()
    if args.no_bytecode:
        ENV["PYTHONDONTWRITEBYTECODE"] = "1"

    tmp = Path(tempfile.mkdtemp(prefix="kpid-cli-"))
    port = free_port()
    cfg = make_config(tmp, port, None, False)
    robot = f"cli{os.getpid() % 100000}"
    out = open(tmp / "daemon.out", "w")
    daemon = subprocess.Popen([sys.executable, "-m", "kpid", "run", "--config", str(cfg), "--robot", robot,
                               "--no-log"], stdout=out, stderr=subprocess.STDOUT, start_new_session=True, cwd=tmp, env=ENV)
    kpid = [sys.executable, "-m", "kpid"]
    common = ["--config", str(cfg), "--robot", robot]
    contract = tmp / "line.json"  # a 1 cm line of the right palm: harmless from any pose, so the daemon stays in hold
    contract.write_text(json.dumps({"version": 1, "id": "bench-line", "specs": [], "motions": {
        "left": None, "right": {"type": "line", "offset_m": [0.0, 0.0, 0.01], "duration_s": 0.5}}}))
    commands = {
        "status": kpid + ["status", *common],
        "state": kpid + ["state", "--count", "1", *common],
        "send": kpid + ["send", str(contract), *common],
        "mode": kpid + ["mode", "hold", *common],
    }
    rows: dict[str, list[float]] = {k: [] for k in commands}
    failures: dict[str, str] = {}
    try:
        t_end = time.monotonic() + 180
        while True:  # until the daemon answers status in hold
            if daemon.poll() is not None:
                raise SystemExit(f"kpid run exited: {(tmp / 'daemon.out').read_text()}")
            dt, rc, last = timed(commands["status"], tmp)
            if rc == 0:
                p = subprocess.run(commands["status"] + ["--json"], cwd=tmp, capture_output=True, text=True, env=ENV, check=False)
                if p.returncode == 0 and json.loads(p.stdout).get("mode") == "hold":
                    break
            if time.monotonic() > t_end:
                raise SystemExit("the daemon did not reach hold within 180 s")
            time.sleep(0.5)
        for _ in range(args.rounds):
            for name, cmd in commands.items():
                dt, rc, last = timed(cmd, tmp)
                if rc != 0:
                    failures[name] = last
                rows[name].append(dt)
        bare = [timed([sys.executable, "-c", "pass"], tmp)[0] for _ in range(args.rounds)]
        conf = [timed([sys.executable, "-c", "import kpid.config"], REPO)[0] for _ in range(args.rounds)]
    finally:
        try:
            os.killpg(daemon.pid, signal.SIGTERM)
            daemon.wait(60)
        except (ProcessLookupError, subprocess.TimeoutExpired):
            os.killpg(daemon.pid, signal.SIGKILL)
        out.close()
    load = os.getloadavg()
    print(f"kpid CLI wall time, {args.rounds} rounds each, load average {load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} "
          f"on {os.cpu_count()} CPUs (target {TARGET_S:g} s each; "
          f"{'no bytecode cache' if args.no_bytecode else 'bytecode cached, as an ordinary install'})")
    print(f"{'command':<34}{'median s':>10}{'min s':>8}{'max s':>8}")
    figures = {}
    for name, cmd in commands.items():
        v = rows[name]
        label = "kpid " + " ".join(cmd[3:5] if name in ("state", "mode") else cmd[3:4])
        figures[name] = {"median_s": statistics.median(v), "min_s": min(v), "max_s": max(v)}
        print(f"{label:<34}{statistics.median(v):>10.3f}{min(v):>8.3f}{max(v):>8.3f}")
    for label, v in (("python -c 'import kpid.config'", conf), ("python -c pass", bare)):
        figures[label] = {"median_s": statistics.median(v), "min_s": min(v), "max_s": max(v)}
        print(f"{label:<34}{statistics.median(v):>10.3f}{min(v):>8.3f}{max(v):>8.3f}")
    for name, last in failures.items():
        print(f"note: kpid {name} exited non-zero at least once: {last}")
    faults = [ln for ln in (tmp / "daemon.out").read_text().splitlines() if "FAULT" in ln]
    if faults:
        print(f"note: the benchmark's daemon faulted (mode/send answers then refuse): {faults[0]}")
    if args.json:
        Path(args.json).write_text(json.dumps({"rounds": args.rounds, "load": load, "figures": figures}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
