"""The daemon end to end: real processes, real Zenoh on loopback, the MCAP log.

One daemon (``kpid run``, its own robot name, a test Zenoh config on a free loopback port, a
temporary log directory) serves the first tests and is stopped with SIGTERM by the last of them;
a second one is killed with ``kill -9`` (its whole process group). Clients here are plain Zenoh
sessions that speak JSON; kpid is imported only to read the log afterwards.
"""

from __future__ import annotations

import copy
import json
import os
import re
import random
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

zenoh = pytest.importorskip("zenoh")

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = REPO / "schemas" / "examples"
START_TIMEOUT_S = 150.0


# ----------------------------------------------------------------------------- harness


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def write_config(d: Path, port: int, rotate_mb: float | None = None, clamp_s: float | None = None,
                 base: str = "sim.toml", extra_toml: str = "", rates: dict | None = None) -> Path:
    """configs/``base`` with the test's Zenoh endpoint and log directory (SCHED_FIFO as configured,
    no mlockall), plus ``extra_toml`` appended."""
    (d / "logs").mkdir(parents=True, exist_ok=True)
    zc = (REPO / "configs" / "zenoh.json5").read_text().replace("7447", str(port))
    (d / "zenoh.json5").write_text(zc)
    text = (REPO / "configs" / base).read_text()
    text = text.replace('dir = "~/.local/share/kpid/logs"', 'dir = "logs"').replace("mlockall = true", "mlockall = false")
    assert 'dir = "logs"' in text
    if clamp_s is not None:
        text, n = re.subn(r"(?m)^clamp_saturation_s = [0-9.]+", f"clamp_saturation_s = {clamp_s}", text)
        assert n == 1
    for key, hz in (rates or {}).items():
        text, n = re.subn(rf"(?m)^{key} = [0-9.]+", f"{key} = {hz}", text)
        assert n == 1, key
    if rotate_mb is not None:
        text = text.replace("rotate_mb = 512.0", f"rotate_mb = {rotate_mb}")
        assert f"rotate_mb = {rotate_mb}" in text
    cfg = d / "kpid.toml"
    cfg.write_text(text + extra_toml)
    return cfg


class Daemon:
    """A ``kpid run`` subprocess (own session / process group) and a plain Zenoh client to it."""

    def __init__(self, d: Path, robot: str, *extra: str, env: dict | None = None, rotate_mb: float | None = None,
                 clamp_s: float | None = None, base: str = "sim.toml", extra_toml: str = "", rates: dict | None = None):
        self.dir, self.robot = d, robot
        self.port = free_port()
        self.cfg = write_config(d, self.port, rotate_mb, clamp_s, base, extra_toml, rates)
        self.out = open(d / "daemon.out", "w")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "kpid", "run", "--config", str(self.cfg), "--robot", robot, *extra],
            stdout=self.out, stderr=subprocess.STDOUT, start_new_session=True, cwd=d,
            env={**os.environ, **(env or {})},
        )
        self.prefix = f"kpi/{robot}"
        self.session = None
        self.events: list[dict] = []
        self.states: list[dict] = []

    def connect(self) -> None:
        conf = zenoh.Config.from_json5(
            '{mode: "client", connect: {endpoints: ["tcp/127.0.0.1:%d"]}, scouting: {multicast: {enabled: false}}}'
            % self.port)
        t_end = time.monotonic() + START_TIMEOUT_S
        while True:
            self.check_running()
            try:
                self.session = zenoh.open(conf)
                break
            except Exception:  # noqa: BLE001 - the daemon's router is not listening yet
                if time.monotonic() > t_end:
                    raise
                time.sleep(0.3)
        s = self.session
        self._subs = [
            s.declare_subscriber(self.prefix + "/events", lambda smp: self.events.append(json.loads(smp.payload.to_bytes()))),
            s.declare_subscriber(self.prefix + "/state", lambda smp: self.states.append(json.loads(smp.payload.to_bytes()))),
        ]
        while not list(s.liveliness().get(self.prefix + "/alive", timeout=1.0)):
            self.check_running()
            if time.monotonic() > t_end:
                raise TimeoutError("the daemon never declared kpi/<robot>/alive")
            time.sleep(0.2)

    def check_running(self) -> None:
        if self.proc.poll() is not None:
            raise RuntimeError(f"kpid run exited with {self.proc.returncode}:\n{self.output()}")

    def output(self) -> str:
        self.out.flush()
        return (self.dir / "daemon.out").read_text()

    def get(self, key: str, payload: bytes | None = None, timeout: float = 30.0) -> dict:
        for r in self.session.get(f"{self.prefix}/{key}", payload=payload, timeout=timeout):
            assert r.ok is not None, r.err.payload.to_bytes()
            return json.loads(r.ok.payload.to_bytes())
        raise TimeoutError(f"no reply on {key}")

    def wait_event(self, kind: str, since: int = 0, timeout: float = 10.0) -> dict:
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            for e in self.events[since:]:
                if e["kind"] == kind:
                    return e
            time.sleep(0.01)
        raise TimeoutError(f"no {kind!r} event; got {[e['kind'] for e in self.events[since:]]}")

    def ensure_hold(self) -> None:
        """Start a test from hold. A shared 2-core VM occasionally stalls a core for >50 ms, which
        the daemon rightly reports as a stale-LowState fault; a test that needs hold resets it."""
        mode = self.get("status")["mode"]
        if mode == "fault":
            assert self.get("mode/reset", timeout=60)["mode"] == "hold"
        elif mode == "idle":
            assert self.get("mode/enable")["mode"] == "hold"
        elif mode == "active":
            assert self.get("mode/hold")["mode"] == "hold"

    def child_pid(self, role: str) -> int:
        """pid of this daemon's ``kpid-<role>`` process (named with prctl; found via its ancestry)."""
        for d in os.listdir("/proc"):
            if not d.isdigit():
                continue
            try:
                if Path(f"/proc/{d}/comm").read_text().strip() != f"kpid-{role}":
                    continue
            except OSError:
                continue
            pid = int(d)
            while pid > 1:
                if pid == self.proc.pid:
                    return int(d)
                try:
                    pid = int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
                except (OSError, IndexError, ValueError):
                    break
        raise LookupError(f"no kpid-{role} process under {self.proc.pid}")

    def log_files(self) -> list[Path]:
        return sorted((self.dir / "logs").glob("*.mcap"))

    def kill(self) -> None:
        if self.session is not None:
            try:
                self.session.close()
            except Exception:  # noqa: BLE001
                pass
            self.session = None
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            self.proc.wait(10)
        self.out.close()
        for p in Path("/dev/shm").glob(f"kpid-{self.robot}-*"):
            p.unlink(missing_ok=True)


@pytest.fixture(scope="module")
def daemon(tmp_path_factory):
    d = Daemon(tmp_path_factory.mktemp("kpid"), f"t{os.getpid() % 100000}a")
    try:
        d.connect()
        yield d
    finally:
        d.kill()


def loop(status: dict, name: str) -> dict:
    return status["loops"][name]


# ----------------------------------------------------------------------------- contract mutations

# the attack suite's mutator (tools/attack.py): one invalid copy of a valid contract, its kind and
# the wire path of the field it broke
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
from attack import mutate


# ----------------------------------------------------------------------------- tests


def test_winch_example_submitted_as_raw_json_is_accepted_and_the_phase_advances(daemon):
    """From a plain Zenoh session: the daemon is alive and holding; schemas/examples/winch_contract.json
    (raw bytes) is accepted on contract/submit, applied, and the published state's phase advances
    (the circle starts from the default stance's right palm: no winch demo needed for this)."""
    st = daemon.get("status")
    assert st["robot"] == daemon.robot and st["backend"] == "mujoco" and st["mode"] == "hold"
    assert {"impedance", "estimator", "adaptation", "backend", "gateway", "logger"} <= set(st["loops"])
    assert st["versions"]["kpid"] and st["log_file"].endswith(".mcap")
    assert st["backend_info"]["sim_time_s"] > 0.0 and "realtime_lag_ms" in st["backend_info"]
    sl = st["loops"]["impedance"]["slack"]  # time left to the 2 ms deadline at the end of a tick
    assert sl["min_us"] <= sl["p1_us"] <= sl["p50_us"] < 2000.0 and sl["p50_us"] > 0.0
    assert st["loops"]["impedance"]["lateness_p99_us"] >= 0.0 and st["loops"]["impedance"]["stalls"] >= 0
    n0 = len(daemon.events)
    reply = daemon.get("contract/submit", (EXAMPLES / "winch_contract.json").read_bytes())
    assert reply["accepted"] is True and reply["id"] == "winch-1" and reply["errors"] == []
    applied = daemon.wait_event("applied", n0)
    assert applied["contract_id"] == "winch-1" and applied["detail"]["latency_s"] < 0.5
    t_end = time.monotonic() + 20
    phases = []
    while time.monotonic() < t_end:
        mine = [s for s in daemon.states if s["contract_id"] == "winch-1" and s["mode"] == "active"]
        phases = [s["phase_s"] for s in mine]
        if len(phases) > 20 and phases[-1] > phases[0] + 0.3:
            break
        time.sleep(0.1)
    assert phases and phases[-1] > phases[0] + 0.3, phases[-5:]
    last = [s for s in daemon.states if s["contract_id"] == "winch-1"][-1]
    assert [s["name"] for s in last["specs"]] == ["crank_tangent", "crank_radial_axial", "wrist_x", "wrist_y", "wrist_z"]
    assert last["hands"]["right"]["active"] is True and len(last["hands"]["right"]["stiffness"]) == 36
    seqs = [s["seq"] for s in daemon.states[-50:]]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    # a new contract replaces the running one (the torque continuity is checked in the log later)
    n1 = len(daemon.events)
    line = {"version": 1, "id": "line-1", "specs": [],
            "motions": {"left": None, "right": {"type": "line", "offset_m": [0.04, 0.0, 0.0], "duration_s": 0.6}}}
    assert daemon.get("contract/submit", json.dumps(line).encode())["accepted"]
    assert daemon.wait_event("applied", n1)["contract_id"] == "line-1"
    done = daemon.wait_event("completed", n1, timeout=10)
    assert done["contract_id"] == "line-1" and done["reason"] == "motions ended"
    time.sleep(0.05)
    assert daemon.get("status")["mode"] == "hold"


def test_mode_commands_reply_with_the_new_mode_or_the_reason(daemon):
    """hold while holding says so, stop goes idle (damping), a contract is refused while idle,
    enable returns to hold, reset outside a fault is a no-op with a note."""
    assert daemon.get("mode/hold") == {"version": 1, "ok": True, "mode": "hold", "reason": "already holding"}
    r = daemon.get("mode/stop", b'{"reason": "test stop"}')
    assert r["ok"] and r["mode"] == "idle"
    rej = daemon.get("contract/submit", (EXAMPLES / "winch_contract.json").read_bytes())
    assert rej["accepted"] is False and "enable" in rej["errors"][0]["reason"]
    r = daemon.get("mode/enable")
    assert r["ok"] and r["mode"] == "hold"
    r = daemon.get("mode/reset")
    assert r["ok"] and r["mode"] == "hold" and "not in fault" in r["reason"]
    bad = daemon.get("mode/stop", b'{"reason": 5}')
    assert bad["ok"] is False and "reason" in bad["reason"]


def test_streamed_references_drive_a_stream_motion_and_a_stale_stream_is_reported(daemon):
    """The teleop example (stream motions): targets streamed on reference/right (world frame,
    starting at the palm's pose and moving 5 cm forward; the hanging arm is singular for vertical
    motion) move the right hand's reference and the palm;
    when they stop for longer than the motion's staleness the daemon reports ``stalled``
    (cause ``stream_stale``) and the core holds the last target."""
    daemon.ensure_hold()
    n0 = len(daemon.events)
    r = daemon.get("contract/submit", (EXAMPLES / "teleop_contract.json").read_bytes())
    assert r["accepted"], r
    daemon.wait_event("applied", n0)
    time.sleep(0.1)
    start = [s for s in daemon.states if s["contract_id"] == "teleop"][-1]["hands"]["right"]
    p0, q0 = start["palm_pos_m"], start["palm_quat_wxyz"]
    pub = daemon.session.declare_publisher(daemon.prefix + "/reference/right")
    n_ev = len(daemon.events)
    for k in range(60):  # 1.2 s at 50 Hz
        x = p0[0] + 0.05 * min(1.0, k / 40)
        pub.put(json.dumps({"version": 1, "hand": "right", "seq": k, "pos_m": [x, p0[1], p0[2]],
                            "quat_wxyz": q0, "frame": "world"}).encode())
        time.sleep(0.02)
    last = [s for s in daemon.states if s["contract_id"] == "teleop"][-1]["hands"]["right"]
    assert abs(last["reference_pos_m"][0] - (p0[0] + 0.05)) < 0.01, (p0, last["reference_pos_m"])
    assert last["palm_pos_m"][0] - p0[0] > 0.02, (p0, last["palm_pos_m"])
    t_end = time.monotonic() + 3.0
    stale = []
    while time.monotonic() < t_end and not stale:
        stale = [e for e in daemon.events[n_ev:] if e["kind"] == "stalled" and e["detail"].get("hand") == "right"]
        time.sleep(0.02)
    assert stale and stale[0]["contract_id"] == "teleop" and stale[0]["detail"]["cause"] == "stream_stale"
    # the left hand, never streamed, was reported stale too, at most once
    assert len([e for e in daemon.events[n0:] if e["kind"] == "stalled" and e["detail"].get("hand") == "left"]) == 1
    pub.undeclare()
    # hold freezes the running (open-ended) contract
    assert daemon.get("mode/hold") == {"version": 1, "ok": True, "mode": "hold", "reason": None}
    assert daemon.get("status")["contract_id"] is None


def test_an_unattainable_force_band_is_reported_once(daemon):
    """A hold with a 20-30 N push along pelvis x on the gain channel only, in free space: no
    stiffness within its bounds can make that force, so after 0.5 s the daemon emits one
    ``band_unattainable`` event naming the spec (and the state flags it)."""
    daemon.ensure_hold()
    c = {"version": 1, "id": "band-1", "motions": {"left": None, "right": {"type": "hold"}},
         "specs": [{"name": "push", "hand": "right", "direction": {"kind": "axis", "axis": [1, 0, 0], "frame": "pelvis"},
                    "requirement": "constrained", "force_range": [20.0, 30.0], "channels": ["gain"]}]}
    n0 = len(daemon.events)
    assert daemon.get("contract/submit", json.dumps(c).encode())["accepted"]
    ev = daemon.wait_event("band_unattainable", n0, timeout=5)
    assert ev["contract_id"] == "band-1" and ev["detail"]["spec"] == 0 and ev["detail"]["name"] == "push"
    assert ev["detail"]["for_s"] >= 0.5 and ev["detail"]["f_min"] == 20.0
    time.sleep(1.0)
    assert len([e for e in daemon.events[n0:] if e["kind"] == "band_unattainable"]) == 1
    last = [s for s in daemon.states if s["contract_id"] == "band-1"][-1]
    assert last["specs"][0]["unattainable"] is True and last["adaptation"]["status"] == "clipped"
    assert daemon.get("mode/hold")["mode"] == "hold"


def _mutation_burst(daemon, docs, rng, n: int, kinds: dict) -> None:
    for _ in range(n):
        doc, kind, path = mutate(rng.choice(docs), rng)
        how = f"{kind} {path}"
        r = daemon.get("contract/submit", json.dumps(doc).encode())
        assert r["accepted"] is False, how
        assert r["errors"] and all(e["reason"] for e in r["errors"]), (how, r)
        assert any(e["path"] not in ("", "$") for e in r["errors"]) or how.startswith("unknown"), (how, r)
        kinds[how.split()[0]] = kinds.get(how.split()[0], 0) + 1


def _misses_and_ticks(daemon) -> tuple[int, int]:
    imp = loop(daemon.get("status"), "impedance")
    return imp["deadline_misses"], imp["ticks"]


def test_malformed_and_1000_mutated_contracts_are_rejected_naming_a_field_without_deadline_misses(daemon):
    """Non-JSON bytes and 1,000 invalid-by-construction mutations of the four example contracts are
    each rejected with at least one {path, reason}, every path naming a field (``$`` only for the
    non-JSON one; an unknown top-level field may be reported at ``$``).

    Validation runs in the gateway (normal scheduler); the impedance loop (SCHED_FIFO where
    permitted) must not miss more deadlines during the burst than while idle. On this shared
    2-core VM an idle daemon misses ~0.1 % of impedance ticks, mostly in machine-wide clusters
    (every loop on a core late by 1-70 ms at once, a few times a minute). So: misses during the
    burst <= 3 x the rate of an equally long quiet window just before it + 10; if a cluster
    lands in the burst window the pair of windows is measured once more (500 mutations) and
    either pair passing is enough — a cost of validation itself would show in both."""
    docs = [json.loads((EXAMPLES / f).read_text()) for f in
            ("winch_contract.json", "box_contract.json", "teleop_contract.json", "writing_contract.json")]
    r = daemon.get("contract/submit", b"{not json")
    assert r["accepted"] is False and r["errors"][0]["path"] == "$"
    rng = random.Random(20240607)
    kinds: dict[str, int] = {}
    results = []
    for n in (1000, 500):
        m0, t0 = _misses_and_ticks(daemon)
        time.sleep(2.0 * n / 1000)
        m1, t1 = _misses_and_ticks(daemon)
        _mutation_burst(daemon, docs, rng, n, kinds)
        m2, t2 = _misses_and_ticks(daemon)
        quiet, burst = m1 - m0, m2 - m1
        allowed = 3.0 * quiet * (t2 - t1) / max(t1 - t0, 1) + 10
        results.append({"quiet": quiet, "burst": burst, "allowed": round(allowed, 1), "burst_ticks": t2 - t1})
        if burst <= allowed:
            break
    assert set(kinds) == {"type", "unknown", "delete", "range", "enum"}
    assert any(r["burst"] <= r["allowed"] for r in results), results


WPDOS = {"id": "wpdos", "motions": {"right": {"type": "waypoints", "frame": "pelvis", "waypoints": [
    {"pos_m": [0.3, -0.15, -0.1], "time_s": 1.0}, {"pos_m": [0.3, -0.15, -0.08], "time_s": 3600.0}]}}, "specs": []}


def _imp_info(daemon) -> dict:
    """The impedance process's info slot, read from the daemon's shared memory."""
    from kpid.daemon import layout as L
    from kpid.daemon.shm import Arena

    name = min(Path("/dev/shm").glob(f"kpid-{daemon.robot}-*")).name
    arena = Arena.attach(name, L.regions())
    try:
        sh = L.Shared(arena)
        return json.loads(sh.imp_info.read_bytes()[1])
    finally:
        arena.close()


def test_the_issues_3600_s_contract_is_rejected_and_the_longest_accepted_one_is_compiled_off_the_loop(daemon):
    """Issue 15 §1: the issue's contract (a 3600 s waypoints path that stalled the 500 Hz loop for
    seconds) is rejected naming the waypoint's time; the same path at 600 s (the longest accepted)
    is compiled in the gateway (the accepted event reports the compile's time) and applied by the
    impedance process, whose compile counter stays 0: its tick restores the plan, never compiles.
    (No wall-clock assertion: the bench, tools/bench_apply.py, measures the ticks.)"""
    daemon.ensure_hold()
    r = daemon.get("contract/submit", json.dumps(WPDOS).encode())
    assert r["accepted"] is False and [e["path"] for e in r["errors"]] == ["motions.right.waypoints[1].time_s"]
    assert "3600" in r["errors"][0]["reason"]
    doc = copy.deepcopy(WPDOS)
    doc["id"] = "wp600"
    doc["motions"]["right"]["waypoints"][1]["time_s"] = 600.0
    since = len(daemon.events)
    r = daemon.get("contract/submit", json.dumps(doc).encode())
    assert r["accepted"] is True, r
    acc = daemon.wait_event("accepted", since)
    assert acc["contract_id"] == "wp600" and acc["detail"]["compile_ms"] > 0
    applied = daemon.wait_event("applied", since)
    assert applied["contract_id"] == "wp600"
    info = _imp_info(daemon)
    assert info["kernel_compiles"] == 0 and info["contract_id"] == "wp600"
    assert daemon.get("mode/hold")["mode"] == "hold"


def test_killed_estimator_damps_the_arms_within_50ms_and_reset_returns_to_hold(daemon):
    """SIGKILL of the estimator process: the supervisor notices, the impedance process writes the
    damping command (the fault event carries both times, from the daemon's monotonic clock) less
    than 50 ms later, the mode is fault and enable is refused; reset restarts the estimator and
    returns to hold."""
    daemon.ensure_hold()
    pid = daemon.child_pid("estimator")
    n0 = len(daemon.events)
    os.kill(pid, signal.SIGKILL)
    ev = daemon.wait_event("fault", n0)
    d = ev["detail"]
    assert d["process"] == "estimator" and d["code"] == "process died" and d["source"] == "supervisor"
    assert 0 <= d["damping_ns"] - d["noticed_ns"] < 50_000_000, d
    assert daemon.get("status")["mode"] == "fault"
    r = daemon.get("mode/enable")
    assert r["ok"] is False and r["mode"] == "fault" and "reset" in r["reason"]
    rej = daemon.get("contract/submit", (EXAMPLES / "winch_contract.json").read_bytes())
    assert rej["accepted"] is False
    r = daemon.get("mode/reset", timeout=60)
    assert r == {"version": 1, "ok": True, "mode": "hold", "reason": None}
    assert daemon.child_pid("estimator") != pid
    t_end = time.monotonic() + 5.0  # the gateway measures rates over 1 s windows: the dead second reads 0
    while True:
        time.sleep(0.3)
        st = daemon.get("status")
        if loop(st, "estimator")["rate_hz"] > 0 or time.monotonic() > t_end:
            break
    assert st["mode"] == "hold" and loop(st, "estimator")["rate_hz"] > 0
    daemon.fault_event = ev


def test_a_paused_simulator_is_a_slow_one_and_a_hung_one_a_fault_that_reset_restarts(daemon):
    """SIGSTOP of the simulated robot's process for 1 s (a busy machine): no fault, the daemon
    still holds (staleness is judged on the simulator's clock). Stopped for longer than
    ``[sim] hung_s`` (3 s): the supervisor faults it as silent on the wall clock (event from the
    supervisor naming the backend). After SIGCONT, reset replaces the backend and holds again."""
    daemon.ensure_hold()
    pid = daemon.child_pid("backend")
    n0 = len(daemon.events)
    os.kill(pid, signal.SIGSTOP)
    try:
        time.sleep(1.0)
    finally:
        os.kill(pid, signal.SIGCONT)
    time.sleep(0.5)
    assert not [e for e in daemon.events[n0:] if e["kind"] == "fault"], daemon.events[n0:]
    assert daemon.get("status")["mode"] == "hold"
    n0 = len(daemon.events)
    os.kill(pid, signal.SIGSTOP)
    try:
        ev = daemon.wait_event("fault", n0, timeout=15.0)
    finally:
        os.kill(pid, signal.SIGCONT)
    d = ev["detail"]
    assert d["code"] == "process silent" and d["source"] == "supervisor" and d["process"] == "backend", ev
    assert "wall-clock" in d["why"] and "hung" in d["why"]
    assert not [e for e in daemon.events[n0:] if e["kind"] == "mode_changed" and e["detail"].get("from") == "?"]
    r = daemon.get("mode/reset", timeout=60)
    assert r["ok"] and r["mode"] == "hold", (r, daemon.events[n0:])
    # the loops that wait for the simulator are not blamed for its pause, nor for the new one's clock
    assert [e["detail"]["process"] for e in daemon.events[n0:] if e["kind"] == "fault"] == ["backend"], daemon.events[n0:]
    assert daemon.child_pid("backend") != pid
    time.sleep(0.3)
    assert daemon.get("status")["mode"] == "hold"


def test_sigterm_damps_exits_0_and_leaves_a_complete_mcap(daemon):
    """SIGTERM: exit code 0; the log file is complete (footer, summary), the mcap library reads it
    and its messages satisfy their channels' JSON Schemas, it holds every stream's channel, the events seen on Zenoh, and the damping LowCmd the fault event names; at every
    ``applied`` event (hold -> contract, contract -> contract) the commanded arm torques move by
    less than 0.5 N·m from one tick to the next."""
    from kpid.log import read_log_with_info

    daemon.session.close()
    daemon.session = None
    daemon.proc.send_signal(signal.SIGTERM)
    assert daemon.proc.wait(60) == 0, daemon.output()
    out = daemon.output()
    assert "arms to damping" in out and "closed" in out
    files = daemon.log_files()
    assert len(files) == 1
    res = read_log_with_info(files[0])
    assert res.complete and not res.recovered and res.undecodable == 0
    topics = {t for t, _, _ in res.messages}
    for t in ("/lowstate", "/lowcmd", "/reference/right", "/theta", "/wrench_estimate", "/wrench_ground_truth",
              "/contract", "/events", "/loop_timing", "/interaction_state", "/adaptation", "/log_stats"):
        assert t in topics, t
    # third-party view: the mcap library's own reader, each JSON channel's JSON Schema on its messages,
    # the 500 Hz CDR channels decoded by mcap-ros2-support from their ros2msg schemas
    jsonschema = pytest.importorskip("jsonschema")
    ros2 = pytest.importorskip("mcap_ros2.decoder")
    from mcap.reader import make_reader

    seen: dict[str, int] = {}
    cdr = {"/lowstate", "/lowcmd", "/reference/left", "/reference/right"}
    factory = ros2.DecoderFactory()
    with open(files[0], "rb") as fh:
        for schema, channel, message in make_reader(fh).iter_messages(log_time_order=False):
            k = seen.get(channel.topic, 0)
            seen[channel.topic] = k + 1
            if k < 3:  # the first few of every channel
                if channel.topic in cdr:
                    assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
                    msg = factory.decoder_for("cdr", schema)(message.data)
                    if channel.topic.startswith("/reference/"):
                        assert len(msg.pos_m) == 3 and msg.hand == channel.topic.rsplit("/", 1)[1]
                    else:
                        assert len(msg.q) == 29
                else:
                    assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
                    jsonschema.validate(json.loads(message.data), json.loads(schema.data))
    assert sum(seen.values()) == res.message_count
    stats = [r for t, _, r in res.messages if t == "/log_stats"][-1]
    assert sum(stats["ring_dropped"].values()) == 0 and stats["records"] > 1000
    kinds = [r["kind"] for t, _, r in res.messages if t == "/events"]
    assert {"accepted", "applied", "rejected", "fault", "mode_changed"} <= set(kinds)
    # every contract was applied without a jump in the commanded arm torques
    cmds = [(ts, r) for t, ts, r in res.messages if t == "/lowcmd"]
    times = [ts for ts, _ in cmds]
    import bisect

    for t, ts, r in res.messages:
        if t == "/events" and r["kind"] == "applied":
            i = bisect.bisect_left(times, r["detail"]["applied_ns"])
            assert times[i] == r["detail"]["applied_ns"]
            step = max(abs(a - b) for a, b in zip(cmds[i][1]["tau"][15:], cmds[i - 1][1]["tau"][15:]))
            assert step < 0.5, (r["contract_id"], step)
    ev = getattr(daemon, "fault_event", None)
    if ev is not None:
        t_damp = ev["detail"]["damping_ns"]  # when the damping LowCmd was written: just after its tick
        i = bisect.bisect_right(times, t_damp) - 1
        damp = cmds[i][1]
        assert t_damp - times[i] < 5_000_000 and damp["damping"] is True and damp["kp"][15] == 0.0


def test_kill_9_leaves_a_log_that_still_reads_and_systemd_hears_ready_and_watchdog(tmp_path):
    """Run with systemd's variables: READY=1 then WATCHDOG=1 arrive as datagrams on $NOTIFY_SOCKET;
    with --no-enable the daemon stays idle. The log rotates at 0.3 MB (one file per part, each a
    complete MCAP). Then ``kill -9`` of the whole daemon (every process of its group): the last
    part has no footer but kpid's reader recovers its complete chunks (the logger ends a chunk
    every 0.5 s)."""
    from kpid.log import read_log_with_info

    sock_path = str(tmp_path / "notify.sock")
    srv = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    srv.bind(sock_path)
    srv.settimeout(START_TIMEOUT_S)
    d = Daemon(tmp_path, f"t{os.getpid() % 100000}b", "--no-enable",
               env={"NOTIFY_SOCKET": sock_path, "WATCHDOG_USEC": "400000"}, rotate_mb=0.3)
    try:
        got = []
        while "WATCHDOG=1" not in got:
            got.append(srv.recv(256).decode())
        assert got.index("READY=1") < got.index("WATCHDOG=1"), got
        d.connect()
        time.sleep(2.0)
        assert d.get("status")["mode"] == "idle"
        arena = Path(f"/dev/shm/kpid-{d.robot}-{d.proc.pid}")
        from kpid.daemon import layout as L
        from kpid.daemon.shm import Arena

        a = Arena.attach(arena.name, L.regions())
        zfiles = json.loads(L.Shared(a).zenoh_shm.read_bytes()[1] or b"[]")
        a.close()
        os.killpg(d.proc.pid, signal.SIGKILL)
        d.proc.wait(10)
        # what the killed daemon left in /dev/shm: its arena and its gateway's Zenoh files, removed at the next
        # start (another program's Zenoh may remove some of those files first: it cleans orphans of its own)
        assert arena.exists() and zfiles, zfiles
        d.session.close()  # a client session may map the router's Zenoh files too
        d.session = None
        time.sleep(0.5)  # the killed processes' mappings go with them
        from kpid.daemon.leftovers import clean, held_by_anyone

        out = clean()
        assert not arena.exists() and d.proc.pid in out.files, out.files
        # each of its Zenoh files is gone, unless a running process still maps it (this test's own
        # process keeps what its Zenoh client mapped until it exits): that one must stay
        assert all(not Path(f).exists() or Path(f).exists() and held_by_anyone([f]) for f in zfiles), (zfiles, out.files)
        files = d.log_files()
        assert len(files) >= 2, files
        topics = set()
        for f in files[:-1]:
            part = read_log_with_info(f)
            assert part.complete and part.message_count > 0
            topics |= {t for t, _, _ in part.messages}
        last = read_log_with_info(files[-1])  # cut off by the kill: no footer, read as far as it goes
        assert not last.complete and last.recovered
        topics |= {t for t, _, _ in last.messages}
        assert {"/lowstate", "/lowcmd", "/wrench_estimate", "/loop_timing"} <= topics, topics
    finally:
        d.kill()
        srv.close()


def test_demo_winch_submits_its_contract_turns_the_crank_and_stops_after_duration(tmp_path):
    """``kpid run --demo winch --duration 12``: the backend builds the winch scene and grasps, the
    daemon submits the task's contract itself once the arms hold (calibrated), the progress line
    shows the contract and the crank's revolutions, and the run ends by itself with exit code 0
    and a complete log, without a fault.

    Turning the crank holds the right wrist pitch motor (5 N·m) at its torque limit for up to
    ~2.6 s at a time; the shipped safety.clamp_saturation_s (3 s) allows that."""
    pytest.importorskip("kpid.sim.tasks.winch")
    from kpid.log import read_log_with_info

    d = Daemon(tmp_path, f"t{os.getpid() % 100000}c", "--demo", "winch", "--duration", "12")
    try:
        assert d.proc.wait(START_TIMEOUT_S) == 0, d.output()
        out = d.output()
        assert "demo winch" in out and "kpid: log " in out
        # the end-of-run summary: faults (none), the simulator against the wall clock, the demo's outcome
        assert "kpid: no faults in this run" in out and "kpid: simulator: " in out and "kpid: demo winch: " in out
        lines = [ln for ln in out.splitlines() if ln.startswith("[kpid ") and "contract=winch" in ln]
        assert lines, out
        revs = float(lines[-1].split("revolutions=")[1].split()[0])
        # KPI turns past 0.7 revolution in those ~10 s (the lockstep: > 1.0); with θ frozen at the
        # contract's start (the adapted θ not reaching the impedance loop) it stalls at 0.34, as KPI-fixed
        assert revs > 0.7, lines
        res = read_log_with_info(d.log_files()[0])
        assert res.complete
        ev = [r for t, _, r in res.messages if t == "/events"]
        assert any(e["kind"] == "accepted" and e["detail"].get("source") == "demo" for e in ev)
        assert not any(e["kind"] == "fault" for e in ev), [e["reason"] for e in ev if e["kind"] == "fault"]
    finally:
        d.kill()


def test_non_default_loop_rates_run_at_their_rates_and_a_contract_completes(tmp_path):
    """[rates] 250 / 125 / 50 Hz: each loop runs at its configured rate (the simulated link stays at
    500 Hz), and a line with a tracking spec is applied, adapted and completes without a fault."""
    d = Daemon(tmp_path, f"t{os.getpid() % 100000}r", "--no-log",
               rates={"impedance_hz": 250.0, "estimator_hz": 125.0, "adaptation_hz": 50.0})
    try:
        d.connect()
        d.ensure_hold()
        time.sleep(1.5)
        st = d.get("status")
        for name, hz in (("impedance", 250.0), ("estimator", 125.0), ("adaptation", 50.0), ("backend", 500.0)):
            assert loop(st, name)["target_rate_hz"] == hz
            assert abs(loop(st, name)["rate_hz"] - hz) < 0.1 * hz, (name, loop(st, name))
        n0 = len(d.events)
        line = {"id": "slow-line", "specs": [{"hand": "right", "direction": {"kind": "tangent"},
                                               "requirement": "tracking", "channels": ["gain"]}],
                "motions": {"right": {"type": "line", "offset_m": [0.0, 0.0, 0.04], "duration_s": 1.5}}}
        assert d.get("contract/submit", json.dumps(line).encode())["accepted"]
        d.wait_event("applied", n0)
        time.sleep(0.5)
        assert any(s.get("specs") and s["adaptation"]["status"] not in ("none", "no_contract") for s in d.states[-20:])
        done = d.wait_event("completed", n0, timeout=20)
        assert done["contract_id"] == "slow-line"
        assert not [e for e in d.events[n0:] if e["kind"] == "fault"]
    finally:
        d.kill()


def test_kill_9_of_the_supervisor_damps_and_stops_every_loop_at_once(tmp_path):
    """``kill -9`` of the supervisor alone (issue 15 §6) while a contract is active: every loop
    process sees it within a tick (pidfd / parent pid / PR_SET_PDEATHSIG) and exits, the impedance
    process writing the damping command first. They used to run on unsupervised for the 2 s
    heartbeat timeout (1.25-2.3 s measured)."""
    from kpid.daemon import layout as L
    from kpid.daemon.shm import Arena

    d = Daemon(tmp_path, f"t{os.getpid() % 100000}k", "--no-log")
    try:
        d.connect()
        d.ensure_hold()
        n0 = len(d.events)
        r = d.get("contract/submit", (EXAMPLES / "teleop_contract.json").read_bytes())
        assert r["accepted"], r
        d.wait_event("applied", n0)
        assert d.get("status")["mode"] == "active"
        pids = {role: d.child_pid(role) for role in ("impedance", "backend", "estimator", "adaptation")}
        arena = Arena.attach(f"kpid-{d.robot}-{d.proc.pid}", L.regions())
        t_kill = time.monotonic()
        os.kill(d.proc.pid, signal.SIGKILL)

        def alive(pid: int) -> bool:
            try:
                return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
            except OSError:
                return False

        gone = {}
        while len(gone) < len(pids) and time.monotonic() - t_kill < 5.0:
            for role, pid in pids.items():
                if role not in gone and not alive(pid):
                    gone[role] = time.monotonic() - t_kill
            time.sleep(0.001)
        d.proc.wait(10)
        assert set(gone) == set(pids), (gone, d.output())
        # a few ms when the host is quiet; the bound leaves room for a loaded 2-core machine
        print("exit after kill -9 of the supervisor [s]:", gone)
        assert max(gone.values()) < 0.5, gone
        sh = L.Shared(arena)
        sh.lowcmd.read()
        assert sh.lowcmd.local.get_int("damping") == 1, "the last LowCmd is not the damping command"
        arena.close()
    finally:
        d.kill()
