"""Mode and status requests under a flood: reply latency, throughput, refusals, impedance misses added.

Starts ``kpid run`` (the simulated G1, the shipped sim.toml with a free port, no log), waits for
hold, then

1. **quiet**: ``--window`` seconds with no request (the impedance deadline misses a window costs
   on this machine anyway, from ``status`` before and after);
2. **mode flood**: ``--mode-clients`` Zenoh sessions send ``--mode-total`` mode commands in all
   (``--commands``, round robin; default ``hold`` while holding: every one answered "already
   holding"), evenly spread over the window, without waiting for the replies (each ``get`` has its
   own reply callback and a 60 s timeout);
3. **status flood**: ``--status-clients`` sessions each ask ``status`` again as soon as the last
   reply came, for the window;

and stops the daemon with SIGTERM (its exit code and whether its output says ``FAULT``). Prints
per flood: replies, refused (a ModeReply ``ok: false`` whose reason starts with ``busy``), errors,
no reply, replies/s, reply latency p50/p99/max, and the impedance deadline misses added (the
window's misses minus the quiet window's).

    python tools/bench_requests.py                      # 1,000 holds in 10 s, 10 status pollers
    python tools/bench_requests.py --commands hold,enable --json out.json

Timing figures: the machine's other load shows; compare runs made one after the other.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_daemon import free_port, make_config


class Client:
    def __init__(self, zenoh, port: int):
        conf = zenoh.Config.from_json5(f'{{mode: "client", connect: {{endpoints: ["tcp/127.0.0.1:{port}"]}}, '
                                       'scouting: {multicast: {enabled: false}}}')
        self.s = zenoh.open(conf)

    def get(self, key: str, timeout: float = 30.0) -> dict:
        for r in self.s.get(key, timeout=timeout):
            if r.ok is None:
                raise RuntimeError(f"{key}: error reply {r.err.payload.to_bytes()!r}")
            return json.loads(r.ok.payload.to_bytes())
        raise TimeoutError(f"no reply on {key} in {timeout} s")


def misses(c: Client, prefix: str) -> dict[str, int]:
    st = c.get(f"{prefix}/status")
    return {n: int(v.get("deadline_misses", 0)) for n, v in st.get("loops", {}).items()}


def ensure_hold(c: Client, prefix: str, notes: list[str], phase: str) -> None:
    """Start a phase from hold: a busy machine can starve a loop into a fault (noted, then reset)."""
    mode = c.get(f"{prefix}/status")["mode"]
    if mode == "hold":
        return
    rep = c.get(f"{prefix}/mode/{'reset' if mode == 'fault' else 'enable'}", timeout=120.0)
    notes.append(f"before {phase}: {mode} -> {rep.get('mode')} ({rep.get('reason') or 'ok'})")


def figures(lat_s: list[float], n_sent: int, n_refused: int, n_err: int, window_s: float) -> dict:
    a = np.asarray(lat_s) * 1e3
    return {"sent": n_sent, "replies": len(lat_s), "refused": n_refused, "errors": n_err,
            "no_reply": n_sent - len(lat_s) - n_err, "replies_per_s": round(len(lat_s) / window_s, 1),
            "p50_ms": round(float(np.percentile(a, 50)), 2) if len(a) else None,
            "p99_ms": round(float(np.percentile(a, 99)), 2) if len(a) else None,
            "max_ms": round(float(a.max()), 2) if len(a) else None}


def mode_flood(clients: list[Client], prefix: str, commands: list[str], total: int, window_s: float) -> dict:
    lock = threading.Lock()
    lat, refused, errors, reasons = [], [0], [0], {}
    t0 = time.monotonic()

    def sender(i: int, c: Client) -> None:
        mine = range(i, total, len(clients))
        for j, k in enumerate(mine):
            t_send = t0 + (k / total) * window_s
            time.sleep(max(0.0, t_send - time.monotonic()))
            sent = time.monotonic()

            def on_reply(r, sent=sent):
                with lock:
                    if r.ok is None:
                        errors[0] += 1
                        return
                    lat.append(time.monotonic() - sent)
                    rep = json.loads(r.ok.payload.to_bytes())
                    if not rep.get("ok") and str(rep.get("reason") or "").startswith("busy"):
                        refused[0] += 1
                    key = f"{rep.get('ok')}: {rep.get('reason')}"
                    reasons[key] = reasons.get(key, 0) + 1

            c.s.get(f"{prefix}/mode/{commands[k % len(commands)]}", handler=on_reply, timeout=60.0)

    th = [threading.Thread(target=sender, args=(i, c)) for i, c in enumerate(clients)]
    for t in th:
        t.start()
    for t in th:
        t.join()
    t_end = time.monotonic() + 60.0
    while time.monotonic() < t_end:  # the last replies (or their 60 s timeout)
        with lock:
            if len(lat) + errors[0] >= total:
                break
        time.sleep(0.05)
    out = figures(lat, total, refused[0], errors[0], window_s)
    out["answers"] = dict(sorted(reasons.items(), key=lambda kv: -kv[1])[:6])
    return out


def status_flood(clients: list[Client], prefix: str, window_s: float) -> dict:
    lock = threading.Lock()
    lat, errors, sent = [], [0], [0]
    t_end = time.monotonic() + window_s

    def poller(c: Client) -> None:
        while time.monotonic() < t_end:
            t = time.monotonic()
            with lock:
                sent[0] += 1
            got = False
            for r in c.s.get(f"{prefix}/status", timeout=30.0):
                got = True
                with lock:
                    if r.ok is None:
                        errors[0] += 1
                    else:
                        lat.append(time.monotonic() - t)
                break
            if not got:
                time.sleep(0.001)

    th = [threading.Thread(target=poller, args=(c,)) for c in clients]
    for t in th:
        t.start()
    for t in th:
        t.join()
    return figures(lat, sent[0], 0, errors[0], window_s)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--window", type=float, default=10.0, help="seconds per phase (quiet, mode flood, status flood)")
    ap.add_argument("--mode-total", type=int, default=1000)
    ap.add_argument("--mode-clients", type=int, default=10)
    ap.add_argument("--commands", default="hold", help="comma-separated mode commands, sent round robin")
    ap.add_argument("--status-clients", type=int, default=10)
    ap.add_argument("--json", help="also write the figures to this JSON file")
    args = ap.parse_args()
    commands = [c.strip() for c in args.commands.split(",") if c.strip()]
    bad = [c for c in commands if c not in ("enable", "hold", "stop", "reset")]
    if bad or not commands:
        raise SystemExit(f"--commands {args.commands!r}: each must be one of enable, hold, stop, reset (got {bad or 'none'})")

    import zenoh

    tmp = Path(tempfile.mkdtemp(prefix="kpid-requests-"))
    port = free_port()
    cfg = make_config(tmp, port, None, False)
    robot = f"req{os.getpid() % 100000}"
    P = f"kpi/{robot}"
    out = open(tmp / "daemon.out", "w")  # noqa: SIM115 - the daemon's output for its lifetime
    proc = subprocess.Popen([sys.executable, "-m", "kpid", "run", "--config", str(cfg), "--robot", robot, "--no-log"],
                            stdout=out, stderr=subprocess.STDOUT, start_new_session=True, cwd=tmp)
    res: dict = {"kpid": None}
    try:
        t_end = time.monotonic() + 180
        main_c = None
        while main_c is None:
            if proc.poll() is not None:
                raise SystemExit(f"kpid run exited: {(tmp / 'daemon.out').read_text()}")
            try:
                main_c = Client(zenoh, port)
            except Exception:  # not listening yet
                if time.monotonic() > t_end:
                    raise
                time.sleep(0.3)
        while not list(main_c.s.liveliness().get(P + "/alive", timeout=1.0)):
            if time.monotonic() > t_end or proc.poll() is not None:
                raise SystemExit(f"the daemon never became alive: {(tmp / 'daemon.out').read_text()}")
            time.sleep(0.2)
        res["kpid"] = subprocess.run([sys.executable, "-c", "import kpid; print(kpid.__file__)"], cwd=tmp,
                                     capture_output=True, text=True, check=False).stdout.strip()  # what the daemon runs
        while main_c.get(P + "/status")["mode"] != "hold" and time.monotonic() < t_end:
            time.sleep(0.2)
        time.sleep(2.0)  # warm-up
        notes: list[str] = []
        res["notes"] = notes
        m0 = misses(main_c, P)
        time.sleep(args.window)
        m1 = misses(main_c, P)
        quiet = m1.get("impedance", 0) - m0.get("impedance", 0)
        res["quiet"] = {"impedance_misses": quiet, "misses": {k: m1[k] - m0.get(k, 0) for k in m1}}

        clients = [Client(zenoh, port) for _ in range(max(args.mode_clients, args.status_clients))]
        ensure_hold(main_c, P, notes, "the mode flood")
        m0 = misses(main_c, P)
        res["mode"] = mode_flood(clients[:args.mode_clients], P, commands, args.mode_total, args.window)
        m1 = misses(main_c, P)
        res["mode"]["impedance_misses"] = m1.get("impedance", 0) - m0.get("impedance", 0)
        res["mode"]["impedance_misses_added"] = res["mode"]["impedance_misses"] - quiet
        res["mode_after"] = main_c.get(P + "/status")["mode"]

        ensure_hold(main_c, P, notes, "the status flood")
        m0 = misses(main_c, P)
        res["status"] = status_flood(clients[:args.status_clients], P, args.window)
        m1 = misses(main_c, P)
        res["status"]["impedance_misses"] = m1.get("impedance", 0) - m0.get("impedance", 0)
        res["status"]["impedance_misses_added"] = res["status"]["impedance_misses"] - quiet
        for c in clients:
            c.s.close()
        main_c.s.close()
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(60)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        out.close()
    text = (tmp / "daemon.out").read_text()
    res["stop"] = {"exit_code": proc.returncode, "fault_in_output": "FAULT" in text,
                   "fault_lines": [ln for ln in text.splitlines() if "FAULT" in ln or "fault(s)" in ln][:5]}

    print(f"kpid from {res['kpid']}; {args.window:g} s windows; commands {','.join(commands)}")
    print(f"quiet window: impedance misses {res['quiet']['impedance_misses']}")
    for name in ("mode", "status"):
        r = res[name]
        print(f"{name:6s}: sent {r['sent']}, replies {r['replies']} ({r['replies_per_s']}/s), refused {r['refused']}, "
              f"errors {r['errors']}, no reply {r['no_reply']}; latency p50 {r['p50_ms']} ms, p99 {r['p99_ms']} ms, "
              f"max {r['max_ms']} ms; impedance misses {r['impedance_misses']} (added {r['impedance_misses_added']:+d})")
    print(f"mode answers: {res['mode'].get('answers')}; mode after: {res['mode_after']}")
    if res.get("notes"):
        print("the machine faulted the daemon: " + "; ".join(res["notes"]))
    print(f"stop (SIGTERM): exit {res['stop']['exit_code']}, FAULT in output: {res['stop']['fault_in_output']}"
          + (f" {res['stop']['fault_lines']}" if res["stop"]["fault_lines"] else ""))
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
