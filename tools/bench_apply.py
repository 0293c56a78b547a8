"""The impedance tick while contracts are applied (issue 15 §1), on a running simulated daemon.

Starts ``kpid run`` (configs/sim.toml, its real-time settings, logging off) on a free loopback
port, enables it, then alternates windows of ``--window`` seconds: a *quiet* window (no
contract) and an *apply* window (a contract submitted every ``--every`` s, cycling through every
task's contracts for seed 0, the issue's waypoints path at the longest accepted duration
(``wp600``, pelvis frame) and 256 waypoints over 600 s around the palm (``wp256``, right_palm
frame: the costliest compile accepted), each followed ``--every``/2 later by a hold contract
so the arm never travels far). Per window it reads the impedance loop's own timing block from
the daemon's shared memory (:mod:`kpid.daemon.timing`): ticks, deadline misses, stalls, and the
step cost (tick duration) and lateness p50/p99/max from the window's histogram (upper bin edges,
bins ~9 % wide). It also prints the compile times the gateway reports (``compile_ms`` in the
``accepted`` events; absent on a daemon that compiles in the impedance tick).

Run it against another checkout with that checkout first on PYTHONPATH (the shared-memory layout
is the checkout's)::

    PYTHONPATH=/work/main python tools/bench_apply.py --rounds 3
    PYTHONPATH=. python tools/bench_apply.py --rounds 3 --json out.json

It also reports the longest tick of each slot of ticks that holds an apply (from the loop's ring
of recent durations: the ticks between a submission and ``--every``/2 later), against the same
statistic over slots of the quiet windows. Medians over the rounds are printed; on a
shared machine, interleave the runs of the two.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

TOOLS = Path(__file__).resolve().parent
CONFIGS = TOOLS.parent / "configs"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def make_config(d: Path, port: int) -> Path:
    (d / "logs").mkdir(parents=True, exist_ok=True)
    (d / "zenoh.json5").write_text((CONFIGS / "zenoh.json5").read_text().replace("7447", str(port)))
    text = (CONFIGS / "sim.toml").read_text().replace('dir = "~/.local/share/kpid/logs"', 'dir = "logs"')
    text = text.replace("mlockall = true", "mlockall = false")
    p = d / "kpid.toml"
    p.write_text(text)
    return p


def contracts() -> list[tuple[str, bytes]]:
    """(id, JSON) of the contracts the apply windows cycle through."""
    sys.path.insert(0, str(TOOLS))
    from bench_compile import task_contracts

    from kpid.wire import encode

    out = [(c.id, encode(c)) for c in task_contracts(0)]
    wp600 = {"id": "wp600", "motions": {"right": {"type": "waypoints", "frame": "pelvis", "waypoints": [
        {"pos_m": [0.3, -0.15, -0.1], "time_s": 1.0}, {"pos_m": [0.3, -0.15, -0.08], "time_s": 600.0}]}}, "specs": []}
    wp256 = {"id": "wp256", "motions": {"right": {"type": "waypoints", "frame": "right_palm", "waypoints": [
        {"pos_m": [0.01 * np.sin(0.3 * k), 0.01 * np.cos(0.3 * k) - 0.01, 0.0], "time_s": 600.0 * (k + 1) / 256}
        for k in range(256)]}}, "specs": []}
    out += [(d["id"], json.dumps(d).encode()) for d in (wp600, wp256)]
    return out


HOLD = json.dumps({"id": "hold-here", "motions": {"left": {"type": "hold"}, "right": {"type": "hold"}},
                   "specs": []}).encode()


class Daemon:
    def __init__(self, d: Path, robot: str):
        self.robot, self.port = robot, free_port()
        cfg = make_config(d, self.port)
        self.out = open(d / "daemon.out", "w")  # noqa: SIM115 - the daemon's output for its whole life
        self.proc = subprocess.Popen([sys.executable, "-m", "kpid", "run", "--config", str(cfg), "--robot", robot,
                                      "--no-log"] if _has_no_log() else
                                     [sys.executable, "-m", "kpid", "run", "--config", str(cfg), "--robot", robot],
                                     stdout=self.out, stderr=subprocess.STDOUT, start_new_session=True, cwd=d)
        self.events: list[dict] = []
        self.lock = threading.Lock()

    def connect(self, timeout: float = 150.0) -> None:
        import zenoh

        conf = zenoh.Config.from_json5(f'{{mode: "client", connect: {{endpoints: ["tcp/127.0.0.1:{self.port}"]}}, '
                                       'scouting: {multicast: {enabled: false}}}')
        t_end = time.monotonic() + timeout
        while True:
            if self.proc.poll() is not None:
                raise RuntimeError("kpid run exited")
            try:
                self.s = zenoh.open(conf)
                break
            except Exception:  # noqa: BLE001 - not listening yet
                if time.monotonic() > t_end:
                    raise
                time.sleep(0.3)
        self.sub = self.s.declare_subscriber(f"kpi/{self.robot}/events", self._on_event)
        while not list(self.s.liveliness().get(f"kpi/{self.robot}/alive", timeout=1.0)):
            if time.monotonic() > t_end:
                raise TimeoutError("no liveliness")
            time.sleep(0.2)

    def _on_event(self, smp) -> None:
        with self.lock:
            self.events.append(json.loads(smp.payload.to_bytes()))

    def get(self, key: str, payload: bytes | None = None, timeout: float = 30.0) -> dict:
        for r in self.s.get(f"kpi/{self.robot}/{key}", payload=payload, timeout=timeout):
            if r.ok is not None:
                return json.loads(r.ok.payload.to_bytes())
        return {}

    def ensure_hold(self) -> None:
        mode = self.get("status").get("mode")
        if mode == "fault":
            self.get("mode/reset", timeout=60)
        elif mode == "idle":
            self.get("mode/enable")
        elif mode == "active":
            self.get("mode/hold")

    def timing_block(self):
        from kpid.daemon import layout as L
        from kpid.daemon.shm import Arena

        name = f"kpid-{self.robot}-{self.proc.pid}"
        self.arena = Arena.attach(name, L.regions())
        return L.Shared(self.arena).timing["impedance"]

    def stop(self) -> None:
        with contextlib.suppress(Exception):
            self.s.close()
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
        self.out.close()


def _has_no_log() -> bool:
    r = subprocess.run([sys.executable, "-m", "kpid", "run", "--help"], capture_output=True, text=True, check=False)
    return "--no-log" in r.stdout


def snapshot(block) -> dict:
    from kpid.daemon import timing as T

    b = np.array(block)
    return {"ticks": int(b[T.TICKS]), "misses": int(b[T.MISSES]), "stalls": int(b[T.STALLS]),
            "hdur": b[T.HDUR0:T.HDUR0 + T.N_BINS].copy(), "hlate": b[T.HLATE0:T.HLATE0 + T.N_BINS].copy()}


def ring_max_us(block, ticks_before: int) -> float | None:
    """The longest step [µs] of the ticks run since the loop's tick count was ``ticks_before``, from
    its ring of recent durations (None if none ran, or they have left the ring)."""
    from kpid.daemon import timing as T

    for _ in range(5):
        b = np.array(block)
        if b[T.POS] == b[T.TICKS]:
            break
    n = int(b[T.TICKS])
    if n <= ticks_before or n - ticks_before > T.RECENT:
        return None
    return max(int(b[T.DUR0 + (i % T.RECENT)]) for i in range(ticks_before, n)) / 1e3


def window(a: dict, b: dict) -> dict:
    from kpid.daemon import timing as T

    def stats(h):
        nz = np.flatnonzero(h)
        top = T.bin_upper_ns(int(nz[-1])) if nz.size else 0.0
        return [round(T.hist_percentile(h, 0.5) / 1e3), round(T.hist_percentile(h, 0.99) / 1e3), round(top / 1e3)]

    hd, hl = b["hdur"] - a["hdur"], b["hlate"] - a["hlate"]
    return {"ticks": b["ticks"] - a["ticks"], "misses": b["misses"] - a["misses"], "stalls": b["stalls"] - a["stalls"],
            "step_us": stats(hd), "late_us": stats(hl)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=3, help="quiet + apply window pairs (default 3)")
    ap.add_argument("--window", type=float, default=10.0, help="seconds per window (default 10)")
    ap.add_argument("--every", type=float, default=0.4, help="seconds between contracts in an apply window")
    ap.add_argument("--json", type=Path, help="write the figures here")
    args = ap.parse_args()
    import kpid

    cons = contracts()
    d = Daemon(Path(tempfile.mkdtemp(prefix="kpid-bench-apply-")), f"ba{os.getpid() % 100000}")
    rows = {"quiet": [], "apply": []}
    submitted = accepted = 0
    apply_ticks: dict[str, list[float]] = {}
    slot_max: dict[str, list[float]] = {"quiet": [], "apply": []}
    from kpid.daemon import timing as T

    try:
        d.connect()
        d.ensure_hold()
        time.sleep(2.0)  # the estimator calibrates
        block = d.timing_block()
        k = 0
        for _ in range(args.rounds):
            d.ensure_hold()
            a = snapshot(block)
            t_end = time.monotonic() + args.window
            while time.monotonic() < t_end:  # the same slots as below, without a contract
                n0 = int(np.array(block)[T.TICKS])
                time.sleep(args.every / 2)
                m = ring_max_us(block, n0)
                if m is not None:
                    slot_max["quiet"].append(m)
            b = snapshot(block)
            rows["quiet"].append(window(a, b))
            d.ensure_hold()
            a = snapshot(block)
            t_end = time.monotonic() + args.window
            while time.monotonic() < t_end:
                cid, body = cons[k % len(cons)]
                k += 1
                n0 = int(np.array(block)[T.TICKS])
                r = d.get("contract/submit", body)
                submitted += 1
                accepted += bool(r.get("accepted"))
                time.sleep(args.every / 2)
                m = ring_max_us(block, n0)  # the slot's ticks include the one that applied it
                if m is not None and r.get("accepted"):
                    slot_max["apply"].append(m)
                    apply_ticks.setdefault(cid, []).append(m)
                d.get("contract/submit", HOLD)
                time.sleep(args.every / 2)
                if d.get("status").get("mode") == "fault":
                    d.ensure_hold()
            b = snapshot(block)
            rows["apply"].append(window(a, b))
    finally:
        d.stop()
    with d.lock:
        comp = [e["detail"]["compile_ms"] for e in d.events if e.get("kind") == "accepted"
                and "compile_ms" in (e.get("detail") or {}) and e.get("contract_id") != "hold-here"]
        applied = sum(1 for e in d.events if e.get("kind") == "applied" and e.get("contract_id") != "hold-here")
        faults = sum(1 for e in d.events if e.get("kind") == "fault")

    def med(rs, key, i=None):
        vals = [r[key] if i is None else r[key][i] for r in rs]
        return statistics.median(vals) if vals else float("nan")

    print(f"kpid from {Path(kpid.__file__).parent.parent}; {args.rounds} rounds of {args.window:g} s quiet + "
          f"{args.window:g} s applying a contract every {args.every:g} s (and a hold between)")
    print(f"contracts: {submitted} submitted, {accepted} accepted, {applied} applied, faults {faults}")
    if comp:
        print(f"gateway compile [ms]: median {statistics.median(comp):.2f}, worst {max(comp):.2f} ({len(comp)} contracts)")
    else:
        print("gateway compile: not reported (this daemon compiles in the impedance tick)")
    print("window   ticks  misses  stalls  step p50/p99/max [us]  lateness p50/p99/max [us]   (medians over rounds)")
    for name in ("quiet", "apply"):
        rs = rows[name]
        print(f"{name:7s} {med(rs, 'ticks'):6.0f} {med(rs, 'misses'):7.0f} {med(rs, 'stalls'):7.0f}  "
              f"{med(rs, 'step_us', 0):5.0f} / {med(rs, 'step_us', 1):5.0f} / {med(rs, 'step_us', 2):6.0f}    "
              f"{med(rs, 'late_us', 0):5.0f} / {med(rs, 'late_us', 1):5.0f} / {med(rs, 'late_us', 2):6.0f}")
    for name, half in (("quiet", args.every / 2), ("apply", args.every / 2)):
        v = sorted(slot_max[name])
        if v:
            print(f"longest tick per {half:g} s slot [us] ({name}{', the slot holding an apply' if name == 'apply' else ''}): "
                  f"median {statistics.median(v):.0f}, p90 {v[int(0.9 * (len(v) - 1))]:.0f}, max {v[-1]:.0f} ({len(v)} slots)")
    if apply_ticks:
        print("  per contract (median/max): " + ", ".join(f"{c} {statistics.median(v):.0f}/{max(v):.0f}"
                                                      for c, v in apply_ticks.items()))
    if args.json:
        args.json.write_text(json.dumps({"kpid": str(Path(kpid.__file__).parent.parent), "rows": rows,
                                         "apply_tick_us": apply_ticks, "slot_max_us": slot_max,
                                         "compile_ms": comp, "submitted": submitted, "accepted": accepted,
                                         "applied": applied, "faults": faults}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
