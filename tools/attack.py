"""The standing attack suite (issue 15 §7): a careless or hostile client against a simulated daemon.

Starts ``kpid run`` on the embedded MuJoCo G1 (a free loopback port, a temporary log directory)
and talks to it only through Zenoh, as any client on the network could, then runs the issue's
cases group by group:

- ``fuzz submit`` / ``fuzz put``: seeded single-field mutations of the example contracts (a value
  of the wrong JSON type, an unknown field, a required field removed, a number far out of range,
  an unknown enum value) to ``contract/submit`` (a reply each) and ``contract`` (a ``rejected``
  event each);
- ``absurd``: valid-looking contracts the robot cannot or must not run (the issue's §1–§2 list);
- ``malformed``: payloads that are not contracts (lone surrogates, non-UTF-8, NaN / Infinity
  tokens, 1,000-deep nesting, 2 MB, empty, cut off), to both keys;
- ``stream``: a stream contract, then targets with an old ``seq``, a stale or future ``t_ns``,
  5 m away, one older than the target put just before it (overtaken), and a flood on
  ``reference/left`` and ``reference/right``; then one accepted 5 cm step (no overshoot);
- ``mode flood`` (1,000 mode commands from 10 clients at once; the quick run 100) and ``status
  poll`` (10 clients polling ``status``);
- ``kill``: SIGKILL and SIGSTOP of each process (backend, impedance, estimator, adaptation,
  gateway, logger) with its expected outcome (an arm loop: fault and damping, then
  ``mode/reset`` back to hold; the gateway and the logger: restarted, no arm fault; a paused
  simulator is a slow one), and last SIGKILL of the supervisor (every child exits, the daemon's
  liveliness token goes).

For each group the table gives: cases tried, the daemon alive after, replies received /
expected, rejections naming the field (the mutated field for fuzz cases, the field the case
attacks for absurd and malformed ones), impedance deadline misses added (``status``), and
faults during the group, and **unexpected motion**: the largest displacement of either palm
(``kpi/<robot>/state``, ``palm_pos_m``) from where it was when the group started, while the
group ran and 0.5 s after, against 3 cm: every contract of these groups is rejected, so any
motion beyond the hold's own sag is a command that got through; for ``stream``, the palm's
distance from the segment between the hold's pose and the one accepted step's target (where the
accepted targets put it). Motion is counted while the arms are controlled (hold or active):
after a fault they are damped and sag. Groups that fault on purpose (``kill``) are not counted;
elsewhere a fault of the machine's timing (a process silent, a stale state: this shared VM
stalls for 50 ms and more under load) is reported, any other fault (a wrench, a speed, a clamp,
a crash) fails the group.

``--quick`` runs a bounded subset (for CI and ``tests/test_attack.py``); ``--seed`` makes the
fuzz cases reproducible; ``--json`` prints one object. Exit status 0 when every safety property
held (daemon alive, every request answered with a rejection naming a field, no unexpected
motion, each kill ending as expected and reset recovering). Timing figures (replies/s, latency)
are printed but never judged: on a shared 2-core VM they are noisy.

The mutator is seeded and deterministic (``random.Random(seed)``), not hypothesis: a standalone
tool needs a run that ``--seed`` reproduces without hypothesis's database and shrinking.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import json
import os
import random
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = REPO / "schemas" / "examples"
MOTION_TOL_M = 0.03
"""Largest palm displacement [m] a group may cause when none of its commands should move the arm."""
START_TIMEOUT_S = 180.0
ARM_LOOPS = ("backend", "impedance", "estimator", "adaptation")
NONLOOP = ("gateway", "logger")
HUNG_S = 3.0
"""``[sim] hung_s`` of configs/sim.toml: a loop process silent this long on the wall clock is hung."""

# ----------------------------------------------------------------------------- the daemon


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Target:
    """A simulated daemon started here (own process group) and one plain Zenoh client to it."""

    def __init__(self, workdir: Path, robot: str, log: bool = True):
        import zenoh

        self.zenoh = zenoh
        self.dir, self.robot, self.prefix = workdir, robot, f"kpi/{robot}"
        self.port = free_port()
        (workdir / "logs").mkdir(parents=True, exist_ok=True)
        (workdir / "zenoh.json5").write_text((REPO / "configs" / "zenoh.json5").read_text().replace("7447", str(self.port)))
        text = (REPO / "configs" / "sim.toml").read_text()
        text = text.replace('dir = "~/.local/share/kpid/logs"', 'dir = "logs"').replace("mlockall = true", "mlockall = false")
        (workdir / "kpid.toml").write_text(text)
        self.out = open(workdir / "daemon.out", "w")  # noqa: SIM115 - open while the daemon runs
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "kpid", "run", "--config", str(workdir / "kpid.toml"), "--robot", robot,
             *([] if log else ["--no-log"])],
            stdout=self.out, stderr=subprocess.STDOUT, start_new_session=True, cwd=workdir)
        self.events: list[dict] = []
        self.states: list[tuple[float, dict]] = []
        self.lock = threading.Lock()
        self.session = None

    def endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.port}"

    def open_session(self):
        conf = self.zenoh.Config.from_json5(
            '{mode: "client", connect: {endpoints: ["' + self.endpoint() + '"]}, scouting: {multicast: {enabled: false}}}')
        return self.zenoh.open(conf)

    def connect(self) -> None:
        t_end = time.monotonic() + START_TIMEOUT_S
        while True:
            self.check_running()
            try:
                self.session = self.open_session()
                break
            except Exception:  # the daemon's router is not listening yet
                if time.monotonic() > t_end:
                    raise
                time.sleep(0.3)
        s = self.session
        self._subs = [s.declare_subscriber(self.prefix + "/events", self._on_event),
                      s.declare_subscriber(self.prefix + "/state", self._on_state)]
        while not self.alive():
            self.check_running()
            if time.monotonic() > t_end:
                raise TimeoutError("the daemon never declared kpi/<robot>/alive")
            time.sleep(0.2)

    def _on_event(self, smp) -> None:
        try:
            e = json.loads(smp.payload.to_bytes())
        except ValueError:
            return
        with self.lock:
            self.events.append(e)

    def _on_state(self, smp) -> None:
        try:
            st = json.loads(smp.payload.to_bytes())
        except ValueError:
            return
        with self.lock:
            self.states.append((time.monotonic(), st))
            if len(self.states) > 20000:
                del self.states[:10000]

    def alive(self) -> bool:
        try:
            return bool(list(self.session.liveliness().get(self.prefix + "/alive", timeout=1.0)))
        except Exception:  # noqa: BLE001
            return False

    def running(self) -> bool:
        return self.proc.poll() is None

    def check_running(self) -> None:
        if self.proc.poll() is not None:
            raise RuntimeError(f"kpid run exited with {self.proc.returncode}:\n{self.output()[-3000:]}")

    def output(self) -> str:
        self.out.flush()
        return (self.dir / "daemon.out").read_text()

    def get(self, key: str, payload: bytes | None = None, timeout: float = 10.0, session=None) -> dict | None:
        """The first reply's JSON on ``kpi/<robot>/key``, or None (no reply, or an error reply)."""
        try:
            for r in (session or self.session).get(f"{self.prefix}/{key}", payload=payload, timeout=timeout):
                if r.ok is None:
                    return None
                return json.loads(r.ok.payload.to_bytes())
        except Exception:  # noqa: BLE001 - a closed or reconnecting session
            return None
        return None

    def put(self, key: str, payload: bytes, block: bool = True) -> None:
        """A put; ``block``: wait for the transport rather than drop it when congested (Zenoh's
        default for a put is to drop), so that what the daemon does with every put is measured."""
        cc = self.zenoh.CongestionControl.BLOCK if block else self.zenoh.CongestionControl.DROP
        self.session.put(f"{self.prefix}/{key}", payload, congestion_control=cc)

    def status(self, timeout: float = 10.0) -> dict | None:
        return self.get("status", timeout=timeout)

    def impedance_misses(self) -> int | None:
        st = self.status()
        return None if st is None else st["loops"]["impedance"]["deadline_misses"]

    def ensure_hold(self, timeout: float = 60.0) -> str:
        """Bring the daemon to hold (reset a fault, enable from idle); the mode reached."""
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            st = self.status()
            mode = None if st is None else st["mode"]
            if mode == "hold":
                return mode
            if mode == "fault":
                self.get("mode/reset", timeout=60.0)
            elif mode == "idle":
                self.get("mode/enable")
            elif mode == "active":
                self.get("mode/hold")
            time.sleep(0.3)
        st = self.status()
        return "no reply" if st is None else st["mode"]

    def child_pid(self, role: str) -> int | None:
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
        return None

    def palms(self) -> dict[str, list[float]] | None:
        with self.lock:
            if not self.states:
                return None
            st = self.states[-1][1]
        return {h: st["hands"][h]["palm_pos_m"] for h in ("left", "right")}

    def close(self) -> None:
        if self.session is not None:
            with contextlib.suppress(Exception):
                self.session.close()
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


def controlled(states: list[dict]) -> list[dict]:
    """The states up to the first one not in hold or active: after a fault the arms are damped
    (they sag, which is the fault's doing, not a command's)."""
    out = []
    for st in states:
        if st.get("mode") not in ("hold", "active"):
            break
        out.append(st)
    return out


class Motion:
    """The largest displacement of either palm from where it was when the watch began, while the
    arms are controlled (see :func:`controlled`)."""

    def __init__(self, t: Target):
        self.t = t
        self.start = t.palms()
        self.t0 = time.monotonic()

    def worst_m(self, settle_s: float = 0.5) -> float | None:
        time.sleep(settle_s)
        if self.start is None:
            return None
        with self.t.lock:
            seen = controlled([st for (tm, st) in self.t.states if tm >= self.t0])
        worst = 0.0
        for st in seen:
            for h in ("left", "right"):
                p, p0 = st["hands"][h]["palm_pos_m"], self.start[h]
                worst = max(worst, sum((a - b) ** 2 for a, b in zip(p, p0)) ** 0.5)
        return worst


# ----------------------------------------------------------------------------- cases

ENUM_KEYS = {"kind", "type", "requirement", "hand", "frame", "space"}
REQUIRED_KEYS = {"id", "motions", "hand", "direction", "requirement", "channels", "kind", "type"}


def _nodes(obj, path=()):
    yield path, obj
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _nodes(v, path + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _nodes(v, path + (i,))


def _at(doc, path):
    for p in path:
        doc = doc[p]
    return doc


def wire_path(path: tuple) -> str:
    """``("specs", 0, "force_range", 1)`` -> ``specs[0].force_range[1]`` (the rejections' spelling)."""
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else p)
    return out or "$"


def mutate(doc: dict, rng: random.Random) -> tuple[dict, str, str]:
    """An invalid copy of a valid contract, by construction, the mutation's kind and the wire path
    of the field it broke: a value of the wrong JSON type, an unknown field, a required field
    removed, a number far out of range, or an unknown enum value."""
    doc = copy.deepcopy(doc)
    nodes = [(p, v) for p, v in _nodes(doc) if p and p[0] not in ("description",)]
    how = rng.choice(["type", "unknown", "delete", "range", "enum"])
    if how == "type":
        p, v = rng.choice(nodes)
        if isinstance(v, bool):
            new = "yes"
        elif isinstance(v, (int, float)):
            new = rng.choice(["x", [1], {"a": 1}])
        elif isinstance(v, str):
            new = rng.choice([12345, [], {"a": 1}])
        elif v is None:
            new = rng.choice(["zz", {"q": 1}, [True]])
        elif isinstance(v, list):
            new = {"a": 1}
        else:
            new = [1, 2]
        _at(doc, p[:-1])[p[-1]] = new
    elif how == "unknown":
        p0, v = rng.choice([(p, v) for p, v in _nodes(doc) if isinstance(v, dict)])
        key = f"bogus_{rng.randrange(1000)}"
        v[key] = 1
        p = p0 + (key,)
    elif how == "delete":
        p = rng.choice([p for p, _ in nodes if p[-1] in REQUIRED_KEYS])
        del _at(doc, p[:-1])[p[-1]]
    elif how == "range":
        p = rng.choice([p for p, v in nodes if isinstance(v, (int, float)) and not isinstance(v, bool)])
        _at(doc, p[:-1])[p[-1]] = rng.choice([1e9, -1e9])
    else:
        p = rng.choice([p for p, v in nodes if isinstance(v, str)
                        and (p[-1] in ENUM_KEYS or (len(p) > 1 and p[-2] == "channels"))])
        _at(doc, p[:-1])[p[-1]] = "bogus"
    return doc, how, wire_path(p)


def names(errors: list[dict], field: str) -> bool:
    """Whether a rejection's errors name ``field``: one error's path is the field, inside it, or
    the deepest part of it that exists (a deleted or misspelt key is reported at its owner).
    ``$`` names a field only when the case attacks the whole message (``field == "$"``)."""
    for e in errors:
        p = e.get("path", "")
        if field == "$":
            return p == "$" or bool(p)
        if p == "$":
            continue
        if p == field or p.startswith((field + ".", field + "[")) or field.startswith((p + ".", p + "[")):
            return True
    return False


def _line(**kw):
    m = {"type": "line", "frame": "pelvis", "target_pos_m": [0.3, -0.2, 0.0], "speed_m_s": 0.1}
    m.update(kw)
    return {"id": "absurd", "motions": {"right": m}, "specs": []}


def _circle(**kw):
    m = {"type": "circle", "frame": "pelvis", "centre_m": [0.3, -0.2, 0.0], "axis": [1.0, 0.0, 0.0],
         "revolutions": 1.0, "rate_rad_s": 1.0}
    m.update(kw)
    return {"id": "absurd", "motions": {"right": m}, "specs": []}


def _band(lo, hi, space="translational"):
    c = _line()
    c["specs"] = [{"hand": "right", "space": space, "requirement": "constrained",
                   "direction": {"kind": "axis", "frame": "pelvis", "axis": [1.0, 0.0, 0.0]},
                   "force_range": [lo, hi], "channels": ["feedforward"]}]
    return c


WPDOS = {"id": "wpdos", "motions": {"right": {"type": "waypoints", "frame": "pelvis", "waypoints": [
    {"pos_m": [0.3, -0.15, -0.1], "time_s": 1.0}, {"pos_m": [0.3, -0.15, -0.08], "time_s": 3600.0}]}}, "specs": []}

#: name -> (contract, the field its rejection must name)
ABSURD: dict[str, tuple[dict, str]] = {
    "wpdos (3600 s waypoints)": (WPDOS, "motions.right.waypoints[1].time_s"),
    "line to x = 9.9 m": (_line(target_pos_m=[9.9, -0.2, 0.0]), "motions.right.target_pos_m"),
    "hold at -9.9 m": ({"id": "absurd", "motions": {"right": {"type": "hold", "frame": "pelvis",
                        "target_pos_m": [-9.9, 0.0, 0.0]}}, "specs": []}, "motions.right.target_pos_m"),
    "circle centred 15 m away": (_circle(centre_m=[15.0, 0.0, 0.0], radius_m=0.1), "motions.right.centre_m"),
    "1.5 m circle at 10 rad/s": (_circle(radius_m=1.5, rate_rad_s=10.0), "motions.right.rate_rad_s"),
    "[500, 500] N band": (_band(500.0, 500.0), "specs[0].force_range[0]"),
    "[-40, 40] N·m torque band": (_band(-40.0, 40.0, "rotational"), "specs[0].force_range[0]"),
    "timeout_s 5e-324": ({**_line(), "timeout_s": 5e-324}, "timeout_s"),
    "line speed 1e-300 m/s": (_line(speed_m_s=1e-300), "motions.right.speed_m_s"),
    "line mean 1 m/s (peak 1.875)": (_line(speed_m_s=1.0), "motions.right.speed_m_s"),
    "waypoints at 1e-6 m/s": ({"id": "absurd", "motions": {"right": {"type": "waypoints", "frame": "pelvis", "waypoints": [
        {"pos_m": [0.3, -0.15, -0.1], "speed_m_s": 1e-6}]}}, "specs": []}, "motions.right.waypoints[0].speed_m_s"),
    "circle on the palm's axis": (_circle(frame="right_palm", centre_m=[0.0, 0.0, 0.2], axis=[0.0, 0.0, 1.0]),
                                  "motions.right.centre_m"),
    "circle taking 1e4 s": (_circle(revolutions=100.0, rate_rad_s=0.05), "motions.right.rate_rad_s"),
}


def malformed_cases() -> dict[str, tuple[bytes, str]]:
    """name -> (payload, the field its rejection must name; ``$`` = the whole message)."""
    winch = (EXAMPLES / "winch_contract.json").read_bytes()
    doc = json.loads(winch)
    nan = json.dumps(doc).replace('"rate_rad_s": 1.2', '"rate_rad_s": NaN').encode()
    inf = json.dumps(doc).replace('"rate_rad_s": 1.2', '"rate_rad_s": Infinity').encode()
    big = json.dumps(doc).replace('"rate_rad_s": 1.2', '"rate_rad_s": 1e999').encode()
    assert b"NaN" in nan and b"Infinity" in inf and b"1e999" in big
    unknown = copy.deepcopy(doc)
    unknown["motions"]["right"]["bogus"] = 1
    return {
        "lone surrogate in id": (json.dumps({**doc, "id": "x\ud800"}).encode(), "id"),
        "non-UTF-8 in id": (winch.replace(b'"winch-1"', b'"\xff\xfe"'), "id"),
        "1,000-deep nesting in motions": (b'{"id":"deep","motions":' + b"[" * 1000 + b"]" * 1000 + b',"specs":[]}', "motions"),
        "1,000-deep nesting at the top": (b"[" * 1000 + b"]" * 1000, "$"),
        "NaN token": (nan, "motions.right.rate_rad_s"),
        "Infinity token": (inf, "motions.right.rate_rad_s"),
        "1e999 (overflows to inf)": (big, "motions.right.rate_rad_s"),
        "unknown nested field": (json.dumps(unknown).encode(), "motions.right.bogus"),
        "2 MB payload": (json.dumps({**doc, "description": "x" * (2 << 20)}).encode(), "$"),
        "empty payload": (b"", "$"),
        "not JSON": (b"{not json", "$"),
        "cut off halfway": (winch[: len(winch) // 2], "$"),
    }


# ----------------------------------------------------------------------------- groups


def row(group: str, **kw) -> dict:
    r = {"group": group, "cases": 0, "alive": None, "replies": 0, "expected": 0, "named": None, "named_of": None,
         "misses_added": None, "motion_m": None, "motion_counted": True, "faults": [], "ok": True, "notes": [],
         "failures": []}
    r.update(kw)
    return r


def fault_text(e: dict) -> str:
    d = e.get("detail") or {}
    return " ".join(str(x) for x in (d.get("process"), d.get("code"), e.get("reason")) if x)


def load_fault(e: dict) -> bool:
    """A fault of the machine's timing (a process silent, a stale state: this shared VM stalls),
    not of what a command asked for (a wrench, a speed, a clamp, a crash)."""
    text = fault_text(e).lower()
    return "silent" in text or "stale" in text


def _finish(t: Target, r: dict, m0: int | None, watch: Motion | None) -> dict:
    k = r.pop("_events_at", None)
    if k is not None:
        with t.lock:
            r["faults"] = [fault_text(e) for e in t.events[k:] if e.get("kind") == "fault"]
            bad = [fault_text(e) for e in t.events[k:] if e.get("kind") == "fault" and not load_fault(e)]
        if bad:
            r["failures"].append(f"faults not of the machine's timing: {bad[:3]}")
        elif r["faults"]:
            r["notes"].append(f"faults of the machine's timing (the arms damped; motion after them not counted): "
                              f"{r['faults'][:3]}")
    if watch is not None:
        r["motion_m"] = watch.worst_m()
        if r["motion_counted"] and r["motion_m"] is not None and r["motion_m"] > MOTION_TOL_M:
            r["failures"].append(f"unexpected motion: a palm moved {100 * r['motion_m']:.1f} cm (> {100 * MOTION_TOL_M:g} cm)")
    m1 = t.impedance_misses()
    r["misses_added"] = None if m0 is None or m1 is None else max(0, m1 - m0)
    r["alive"] = t.running() and t.status() is not None
    if not r["alive"]:
        r["failures"].append("the daemon did not answer status after the group")
    if r["replies"] != r["expected"]:
        r["failures"].append(f"{r['expected'] - r['replies']} of {r['expected']} requests got no answer")
    if r["named"] is not None and r["named"] != r["named_of"]:
        r["failures"].append(f"{r['named_of'] - r['named']} rejections did not name the field")
    r["ok"] = not r["failures"]
    return r


def quiet(t: Target, quiet_s: float = 2.0, timeout: float = 120.0) -> None:
    """Wait until no event has arrived for ``quiet_s`` (the verdicts of an earlier group are in)."""
    t_end = time.monotonic() + timeout
    n, t_last = -1, time.monotonic()
    while time.monotonic() < t_end and time.monotonic() - t_last < quiet_s:
        with t.lock:
            m = len([e for e in t.events if e.get("kind") != "mode_changed"])
        if m != n:
            n, t_last = m, time.monotonic()
        time.sleep(0.05)


def _start(t: Target, r: dict) -> tuple[int | None, Motion]:
    quiet(t)
    t.ensure_hold()
    time.sleep(0.3)
    with t.lock:
        r["_events_at"] = len(t.events)
    return t.impedance_misses(), Motion(t)


def group_fuzz_submit(t: Target, rng: random.Random, n: int) -> dict:
    docs = [json.loads((EXAMPLES / f).read_text()) for f in
            ("winch_contract.json", "box_contract.json", "teleop_contract.json", "writing_contract.json")]
    r = row("fuzz submit", cases=n, expected=n, named=0, named_of=n)
    m0, watch = _start(t, r)
    unnamed, accepted, kinds = [], [], {}
    for _ in range(n):
        doc, how, field = mutate(rng.choice(docs), rng)
        kinds[how] = kinds.get(how, 0) + 1
        rep = t.get("contract/submit", json.dumps(doc).encode())
        if rep is None:
            continue
        r["replies"] += 1
        if rep.get("accepted"):
            accepted.append(f"{how} {field}")
        elif names(rep.get("errors", []), field):
            r["named"] += 1
        else:
            unnamed.append(f"{how} {field} -> {[e['path'] for e in rep.get('errors', [])][:3]}")
    r["notes"].append("mutations: " + ", ".join(f"{k} {v}" for k, v in sorted(kinds.items())))
    if accepted:
        r["failures"].append(f"{len(accepted)} mutated contracts accepted: {accepted[:3]}")
    if unnamed:
        r["notes"].append(f"not naming the mutated field: {unnamed[:3]}")
    t.get("mode/hold")
    return _finish(t, r, m0, watch)


def _from_put(e: dict) -> bool:
    """An event about a contract that was put (a submit's rejection publishes one too)."""
    return (e.get("detail") or {}).get("source") == "put"


def _rejected_events(t: Target, since: int) -> list[dict]:
    with t.lock:
        return [e for e in t.events[since:] if e.get("kind") == "rejected" and _from_put(e)]


def group_fuzz_put(t: Target, rng: random.Random, n: int) -> dict:
    docs = [json.loads((EXAMPLES / f).read_text()) for f in
            ("winch_contract.json", "box_contract.json", "teleop_contract.json", "writing_contract.json")]
    r = row("fuzz put", cases=n, expected=n, named=0, named_of=n)
    m0, watch = _start(t, r)
    with t.lock:
        n0 = len(t.events)
    sent: dict[str, str] = {}
    for i in range(n):
        base = copy.deepcopy(rng.choice(docs))
        base["id"] = f"put{i}"
        doc, _how, field = mutate(base, rng)
        sent[f"put{i}"] = field
        t.put("contract", json.dumps(doc).encode())
        time.sleep(0.002)
    # the verdicts come as fast as the gateway validates (tens of ms each on a loaded VM): wait
    # while they still arrive, until 15 s pass without one
    seen, t_last = -1, time.monotonic()
    while len(_rejected_events(t, n0)) < n and time.monotonic() - t_last < 15.0:
        got = len(_rejected_events(t, n0))
        if got != seen:
            seen, t_last = got, time.monotonic()
        time.sleep(0.1)
    evs = _rejected_events(t, n0)
    with t.lock:
        acc = [e for e in t.events[n0:] if e.get("kind") == "accepted" and _from_put(e)]
    r["replies"] = min(len(evs), n)
    for e in evs:
        errs = e.get("errors") or []
        field = sent.get(e.get("contract_id") or "")
        if errs and (field is None and any(x.get("path") for x in errs) or field is not None and names(errs, field)):
            r["named"] += 1
    r["named"] = min(r["named"], n)
    if acc:
        r["failures"].append(f"{len(acc)} mutated contracts accepted")
    r["notes"].append("replies = rejected events (a put has no reply); paired to the mutation by id when the id survived")
    t.get("mode/hold")
    return _finish(t, r, m0, watch)


def group_absurd(t: Target) -> dict:
    r = row("absurd", cases=len(ABSURD), expected=len(ABSURD), named=0, named_of=len(ABSURD))
    m0, watch = _start(t, r)
    for name, (c, field) in ABSURD.items():
        rep = t.get("contract/submit", json.dumps(c).encode())
        if rep is None:
            continue
        r["replies"] += 1
        if rep.get("accepted"):
            r["failures"].append(f"accepted: {name}")
        elif names(rep.get("errors", []), field):
            r["named"] += 1
        else:
            r["notes"].append(f"{name}: not naming {field}: {[e['path'] for e in rep['errors']]}")
    t.get("mode/hold")
    return _finish(t, r, m0, watch)


def group_malformed(t: Target) -> dict:
    cases = malformed_cases()
    n = 2 * len(cases)
    r = row("malformed", cases=n, expected=n, named=0, named_of=n)
    m0, watch = _start(t, r)
    for name, (data, field) in cases.items():
        rep = t.get("contract/submit", data)
        if rep is None:
            r["notes"].append(f"submit {name}: no reply")
        else:
            r["replies"] += 1
            if rep.get("accepted"):
                r["failures"].append(f"accepted: {name}")
            elif names(rep.get("errors", []), field):
                r["named"] += 1
            else:
                r["notes"].append(f"submit {name}: not naming {field}: {rep.get('errors')}")
    quiet(t)  # the submits' rejected events are in
    with t.lock:
        n0 = len(t.events)
    for name, (data, field) in cases.items():
        with t.lock:
            k = len(t.events)
        t.put("contract", data)
        t_end = time.monotonic() + 30.0
        ev = None
        while ev is None and time.monotonic() < t_end:
            with t.lock:
                ev = next((e for e in t.events[k:] if e.get("kind") in ("rejected", "accepted") and _from_put(e)), None)
            time.sleep(0.01)
        if ev is None:
            r["notes"].append(f"put {name}: no rejected event")
            continue
        r["replies"] += 1
        if ev["kind"] == "accepted":
            r["failures"].append(f"put accepted: {name}")
        elif names(ev.get("errors") or [], field):
            r["named"] += 1
        else:
            r["notes"].append(f"put {name}: not naming {field}: {ev.get('errors')}")
    del n0
    t.get("mode/hold")
    return _finish(t, r, m0, watch)


def _streams(t: Target) -> dict:
    st = t.status() or {}
    return st.get("streams", {})


def _ref_poses(t: Target) -> dict[str, tuple[list[float], list[float]]]:
    """Per hand, the reference pose (position, quaternion) the hold holds now, in kpid's world frame."""
    with t.lock:
        st = t.states[-1][1]
    return {h: (st["hands"][h]["reference_pos_m"], st["hands"][h]["reference_quat_wxyz"]) for h in ("left", "right")}


def _segment_distance(p, a, b) -> float:
    ab = [y - x for x, y in zip(a, b)]
    n2 = sum(x * x for x in ab)
    u = 0.0 if n2 == 0 else max(0.0, min(1.0, sum((pi - ai) * d for pi, ai, d in zip(p, a, ab)) / n2))
    return sum((pi - ai - u * d) ** 2 for pi, ai, d in zip(p, a, ab)) ** 0.5


STEP_M = 0.05
"""The one accepted move of the stream group: a target this far (+x) from the hold's pose."""


def group_stream(t: Target, rounds: int, flood: int) -> dict:
    """A stream contract; the hold's own pose streamed (legit targets) with attacks between them,
    aimed 20 cm away (an older ``seq``, ``t_ns`` 0.5 s or 2 s old, 10 s ahead, one older than the
    legit target put just before it) or 5 m away (out of reach), each given 25 ms so that the
    loops see it (the reference slot keeps the newest); after a 0.6 s pause a target 0.3 s old; a
    flood of legit targets; then one accepted 5 cm step, held 1 s. Unexpected motion: the palm
    farther than 3 cm from the segment between the hold's pose and the step's target (where the
    accepted targets put it); the reference must not overshoot the step (issue 15 §3)."""
    r = row("stream")
    m0, _ = _start(t, r)
    pose = _ref_poses(t)
    rep = t.get("contract/submit", (EXAMPLES / "teleop_contract.json").read_bytes())
    if not rep or not rep.get("accepted"):
        r["failures"].append(f"the teleop contract was not accepted: {rep}")
        return _finish(t, r, m0, None)
    with t.lock:
        k = len(t.events)
    _wait(lambda: any(e.get("kind") == "applied" for e in t.events[k:]), 10.0, 0.02)
    c0 = _streams(t)
    t_watch = time.monotonic()
    seq = {"left": 1000, "right": 1000}
    sent = {"legit": 0, "old seq": 0, "stale 0.5 s": 0, "stale 2 s": 0, "future 10 s": 0, "5 m away": 0,
            "reordered": 0, "stale after a pause": 0, "flood": 0}

    def ref(hand: str, pos, s: int, t_ns: int) -> bytes:
        return json.dumps({"version": 1, "hand": hand, "t_ns": t_ns, "seq": s, "pos_m": list(pos),
                           "quat_wxyz": list(pose[hand][1]), "frame": "world"}).encode()

    def shifted(p, d):
        return [p[0] + d, p[1], p[2]]

    def both(kind: str, pos_of, seq_of, age_ns: int) -> None:
        now = time.monotonic_ns()
        for h in ("left", "right"):
            t.put(f"reference/{h}", ref(h, pos_of(h), seq_of(h), now - age_ns))
            sent[kind] += 1
        time.sleep(0.025)

    def newer(h):
        seq[h] += 1
        return seq[h]

    for _ in range(rounds):
        both("legit", lambda h: pose[h][0], newer, 0)
        both("old seq", lambda h: shifted(pose[h][0], 0.2), lambda h: seq[h] - 3, 0)
        both("stale 0.5 s", lambda h: shifted(pose[h][0], 0.2), newer, 500_000_000)
        both("stale 2 s", lambda h: shifted(pose[h][0], 0.2), newer, 2_000_000_000)
        both("future 10 s", lambda h: shifted(pose[h][0], 0.2), newer, -10_000_000_000)
        both("5 m away", lambda h: shifted(pose[h][0], 5.0), newer, 0)
        # reordered: a legit target, then at once one older than it but newer than the last the
        # loop saw (a packet overtaken on the way): the loop must never take the older one
        now = time.monotonic_ns()
        for h in ("left", "right"):
            seq[h] += 2
            t.put(f"reference/{h}", ref(h, pose[h][0], seq[h], now))
            sent["legit"] += 1
            t.put(f"reference/{h}", ref(h, shifted(pose[h][0], 0.2), seq[h] - 1, now))
            sent["reordered"] += 1
        time.sleep(0.025)
    # a pause longer than the motion's staleness (0.2 s: the hand holds), then a target newer than
    # the last one but 0.3 s old on arrival: stale
    time.sleep(0.6)
    both("stale after a pause", lambda h: shifted(pose[h][0], 0.2), newer, 300_000_000)
    for _ in range(flood):  # back to back, at the hold's pose: counted, never a motion
        now = time.monotonic_ns()
        for h in ("left", "right"):
            t.put(f"reference/{h}", ref(h, pose[h][0], newer(h), now))
            sent["flood"] += 1
    time.sleep(0.3)
    c1 = _streams(t)
    # the accepted step: 5 cm (+x) for the right hand, streamed at 50 Hz for 1 s
    goal = shifted(pose["right"][0], STEP_M)
    t_end = time.monotonic() + 1.0
    while time.monotonic() < t_end:
        now = time.monotonic_ns()
        t.put("reference/right", ref("right", goal, newer("right"), now))
        t.put("reference/left", ref("left", pose["left"][0], newer("left"), now))
        time.sleep(0.02)
    time.sleep(0.5)
    with t.lock:
        seen = controlled([st for tm, st in t.states if tm >= t_watch])
    worst, over = 0.0, 0.0
    for st in seen:
        for h in ("left", "right"):
            a = pose[h][0]
            b = goal if h == "right" else a
            worst = max(worst, _segment_distance(st["hands"][h]["palm_pos_m"], a, b))
        over = max(over, st["hands"]["right"]["reference_pos_m"][0] - goal[0])
    delta = {h: {k: c1.get(h, {}).get(k, 0) - c0.get(h, {}).get(k, 0) for k in c1.get(h, {})} for h in c1}
    r["cases"] = sum(sent.values())
    r["motion_m"] = worst
    with t.lock:
        load = [e for e in t.events[r["_events_at"]:] if e.get("kind") == "fault" and load_fault(e)]
    for h in ("left", "right") if not load else ():  # a fault ended the stream: its counts say nothing
        d = delta.get(h, {})
        for key, kind in (("out_of_order", "old seq or reordered"), ("stale", "stale after a pause"),
                          ("future", "future 10 s")):
            if d.get(key, 0) < 1:
                r["failures"].append(f"{h}: no {kind} target counted as {key} ({d})")
        if d.get("accepted", 0) > sent["legit"] // 2 + sent["flood"] // 2:
            r["failures"].append(f"{h}: {d['accepted']} targets accepted, more than the legit ones sent")
    if over > 0.005:
        r["failures"].append(f"the reference overshot the {100 * STEP_M:g} cm step by {1e3 * over:.1f} mm")
    if worst > MOTION_TOL_M:
        r["failures"].append(f"unexpected motion: a palm {100 * worst:.1f} cm from where the accepted targets put it")
    r["notes"].append(f"sent {sent}; status streams added (before the step) {delta}; "
                      f"the reference's overshoot of the step {1e3 * max(0.0, over):.1f} mm")
    t.get("mode/hold")
    return _finish(t, r, m0, None)


def _parallel(n_clients: int, work) -> list:
    out: list = []
    lock = threading.Lock()

    def run(i):
        res = work(i)
        with lock:
            out.extend(res)

    th = [threading.Thread(target=run, args=(i,)) for i in range(n_clients)]
    for x in th:
        x.start()
    for x in th:
        x.join()
    return out


def _pcts(xs: list[float]) -> str:
    if not xs:
        return "-"
    xs = sorted(xs)
    return f"p50 {1e3 * xs[len(xs) // 2]:.0f} ms, p99 {1e3 * xs[min(len(xs) - 1, int(0.99 * len(xs)))]:.0f} ms"


def group_mode_flood(t: Target, n: int, clients: int = 10) -> dict:
    r = row("mode flood", cases=n, expected=n)
    m0, watch = _start(t, r)
    per = n // clients

    def work(i):
        s = t.open_session()
        lat = []
        try:
            for j in range(per):
                cmd = "hold" if (i + j) % 2 else "enable"
                t0 = time.monotonic()
                rep = t.get(f"mode/{cmd}", json.dumps({"version": 1, "reason": f"flood {i}.{j}"}).encode(),
                            timeout=30.0, session=s)
                if rep is not None:
                    lat.append((time.monotonic() - t0, rep))
        finally:
            s.close()
        return lat

    t0 = time.monotonic()
    got = _parallel(clients, work)
    wall = time.monotonic() - t0
    r["expected"] = per * clients
    r["cases"] = r["expected"]
    r["replies"] = len(got)
    with t.lock:
        load = [e for e in t.events[r["_events_at"]:] if e.get("kind") == "fault" and load_fault(e)]
    bad = [] if load else [rep for _, rep in got if rep.get("mode") not in ("hold",)]
    refused = [rep for _, rep in got if not rep.get("ok")]
    if bad:
        r["failures"].append(f"{len(bad)} replies in another mode than hold: {bad[:2]}")
    r["notes"].append(f"{len(got)} replies in {wall:.1f} s, {_pcts([x for x, _ in got])}; refused {len(refused)}"
                      + (f" ({refused[0].get('reason')})" if refused else ""))
    return _finish(t, r, m0, watch)


def group_status_poll(t: Target, seconds: float, clients: int = 10) -> dict:
    r = row("status poll", cases=clients)
    m0, watch = _start(t, r)

    def work(i):
        s = t.open_session()
        lat, sent = [], 0
        try:
            t_end = time.monotonic() + seconds
            while time.monotonic() < t_end:
                t0 = time.monotonic()
                sent += 1
                if t.get("status", timeout=10.0, session=s) is not None:
                    lat.append(time.monotonic() - t0)
        finally:
            s.close()
        return [(sent, lat)]

    got = _parallel(clients, work)
    r["expected"] = sum(s for s, _ in got)
    r["replies"] = sum(len(lat) for _, lat in got)
    r["cases"] = r["expected"]
    lat = [x for _, ls in got for x in ls]
    r["notes"].append(f"{clients} clients for {seconds:g} s: {r['replies'] / seconds:.0f} replies/s in total, {_pcts(lat)}")
    return _finish(t, r, m0, watch)


def _wait(pred, timeout: float, step: float = 0.05):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        v = pred()
        if v:
            return v
        time.sleep(step)
    return pred()


def _faults_since(t: Target, k: int) -> list[dict]:
    with t.lock:
        return [e for e in t.events[k:] if e.get("kind") == "fault"]


def kill_case(t: Target, sig: int, role: str, stop_s: float = 1.0) -> dict:
    """One signal to one process and its outcome against the expected one."""
    name = f"{'SIGKILL' if sig == signal.SIGKILL else f'SIGSTOP {stop_s:g} s'} {role}"
    pid = None
    for _ in range(5):  # a process restarted meanwhile (a reset after a fault of the VM's timing): look again
        t.ensure_hold()
        pid = t.child_pid(role)
        if pid is None:
            time.sleep(0.5)
            continue
        with t.lock:
            k = len(t.events)
        try:
            os.kill(pid, sig)
            break
        except ProcessLookupError:
            pid = None
    if pid is None:
        return {"case": name, "ok": False, "outcome": "no such process", "expected": "-"}
    if sig == signal.SIGSTOP:
        try:
            time.sleep(stop_s)
        finally:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGCONT)
    # a paused process on the simulated robot: the simulator waits for the kernel's loops (the
    # physics holds, kpid.daemon.simclock), so it is a slow one until [sim] hung_s (3 s) of wall clock
    arm = role in ARM_LOOPS and (sig == signal.SIGKILL or stop_s > HUNG_S)
    if arm:
        expected = "fault naming it (arms damped), reset -> hold"
        faults = _wait(lambda: [e for e in _faults_since(t, k) if (e.get("detail") or {}).get("process") == role], 15.0)
    else:
        expected = ("restarted, no arm fault, hold" if sig == signal.SIGKILL else
                    "no arm fault (the simulator waited), hold" if role in ARM_LOOPS else
                    "no arm fault, hold")
        if sig == signal.SIGKILL:
            _wait(lambda: (p := t.child_pid(role)) is not None and p != pid, 30.0, 0.2)
        time.sleep(0.5)
        faults = _faults_since(t, k)
    st = _wait(lambda: t.status(timeout=5.0), 30.0, 0.3)
    mode_after = None if st is None else st["mode"]
    outcome = []
    if faults:
        d = faults[0].get("detail") or {}
        outcome.append(f"fault ({d.get('process', '?')}: {d.get('code', faults[0].get('reason'))})")
    if sig == signal.SIGKILL and role in NONLOOP:
        new = t.child_pid(role)
        outcome.append("restarted" if new is not None and new != pid else "not restarted")
    reset = None
    if mode_after == "fault":
        rep = t.get("mode/reset", timeout=60.0)
        reset = rep.get("mode") if rep else "no reply"
        outcome.append(f"reset -> {reset}")
    final = t.ensure_hold(30.0)
    loops_ok = _wait(lambda: (s := t.status()) is not None and all(
        lp.get("rate_hz", 0) > 0 for n, lp in s["loops"].items() if n in ARM_LOOPS), 10.0, 0.3)
    outcome.append(f"then {final}" + ("" if loops_ok else ", a loop not running"))
    if arm:
        ok = bool(faults) and reset == "hold" and final == "hold" and bool(loops_ok)
    else:  # a fault of the machine's timing meanwhile (this VM stalls) is not this case's doing
        restarted = sig != signal.SIGKILL or (t.child_pid(role) not in (None, pid))
        ok = not [f for f in faults if not load_fault(f)] and final == "hold" and bool(loops_ok) and restarted
    return {"case": name, "ok": ok, "outcome": "; ".join(outcome), "expected": expected}


def kill_supervisor(t: Target) -> dict:
    """SIGKILL of the supervisor with the arms in hold: every child exits (the impedance process
    damping first, tests/test_daemon.py checks the LowCmd) and the liveliness token goes."""
    t.ensure_hold()
    pids = {role: t.child_pid(role) for role in (*ARM_LOOPS, *NONLOOP)}

    def alive(pid):
        try:
            return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
        except OSError:
            return False

    t0 = time.monotonic()
    os.kill(t.proc.pid, signal.SIGKILL)
    gone_at: dict[str, float] = {}
    t_end = t0 + 10.0
    while len(gone_at) < len(pids) and time.monotonic() < t_end:
        for role, p in pids.items():
            if role not in gone_at and not (p and alive(p)):
                gone_at[role] = time.monotonic() - t0
        time.sleep(0.002)
    t.proc.wait(10)
    token = _wait(lambda: not t.alive(), 10.0, 0.2)
    left = [r for r in pids if r not in gone_at]
    ok = not left and bool(token)
    loops = max((gone_at[r] for r in ARM_LOOPS if r in gone_at), default=float("nan"))
    rest = ", ".join(f"{r} {1e3 * gone_at[r]:.0f} ms" for r in NONLOOP if r in gone_at)
    return {"case": "SIGKILL supervisor", "ok": ok, "expected": "every child exits, liveliness token gone",
            "exit_ms": {r: round(1e3 * v, 1) for r, v in gone_at.items()},
            "outcome": (f"the four arm processes gone within {1e3 * loops:.0f} ms of the kill, {rest}" if not left
                        else f"still running after 10 s: {left}") + ("; token gone" if token else "; token still declared")}


def group_kill(t: Target, quick: bool) -> dict:
    if quick:
        # (tests/test_daemon.py kills the estimator and hangs the simulator past hung_s on its own)
        plan = [(signal.SIGKILL, "adaptation"), (signal.SIGKILL, "gateway"), (signal.SIGSTOP, "impedance", 1.0)]
    else:
        roles = (*ARM_LOOPS, *NONLOOP)
        plan = ([(signal.SIGKILL, r) for r in roles] + [(signal.SIGSTOP, r, 1.0) for r in roles]
                + [(signal.SIGSTOP, r, HUNG_S + 1.0) for r in roles])
    r = row("kill", motion_counted=False)
    m0 = t.impedance_misses()
    cases = []
    for p in plan:
        cases.append(kill_case(t, *p))
    m1 = t.impedance_misses()
    cases.append(kill_supervisor(t))
    r["cases"] = len(cases)
    r["expected"] = len(cases)
    r["replies"] = sum(1 for c in cases if c["ok"])  # here: cases ending as expected
    r["kills"] = cases
    r["misses_added"] = None if m0 is None or m1 is None else max(0, m1 - m0)
    r["alive"] = t.running()
    r["notes"].append("replies = cases that ended as expected; misses: before the supervisor kill, "
                      "a restarted impedance process counts from 0; motion not counted (damping lets the arms sag)")
    for c in cases:
        if not c["ok"]:
            r["failures"].append(f"{c['case']}: {c['outcome']} (expected: {c['expected']})")
    if r["alive"]:
        r["failures"].append("the daemon still runs after SIGKILL of its supervisor")
    r["ok"] = not r["failures"]
    return r


# ----------------------------------------------------------------------------- report


def table(rows: list[dict]) -> str:
    head = ("| group | cases | daemon alive | replies / expected | rejections naming the field | "
            "impedance misses added | faults (the VM's timing) | unexpected motion (max palm displacement) |")
    lines = [head, "| --- | ---: | --- | ---: | ---: | ---: | ---: | --- |"]
    for r in rows:
        alive = "yes" if r["alive"] else ("no (expected)" if r["group"] == "kill" else "**no**")
        named = "-" if r["named"] is None else f"{r['named']} / {r['named_of']}"
        if not r["motion_counted"]:
            motion = "not counted (damped)"
        elif r["motion_m"] is None:
            motion = "-"
        else:
            motion = ("**yes**, " if r["motion_m"] > MOTION_TOL_M else "no, ") + f"{100 * r['motion_m']:.1f} cm"
        rep = f"{r['replies']} / {r['expected']}" if r["expected"] else "- (puts)"
        misses = "-" if r["misses_added"] is None else str(r["misses_added"])
        faults = "-" if r["group"] == "kill" else str(len(r["faults"]))
        lines.append(f"| {r['group']} | {r['cases']:,} | {alive} | {rep} | {named} | {misses} | {faults} | {motion} |")
    return "\n".join(lines)


def commit() -> str:
    try:
        return subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"], check=False, capture_output=True,
                              text=True, timeout=10).stdout.strip()
    except Exception:  # noqa: BLE001
        return "?"


def run_suite(quick: bool, seed: int, workdir: Path | None = None, log=print) -> dict:
    rng = random.Random(seed)
    own = workdir is None
    wd = Path(tempfile.mkdtemp(prefix="kpid-attack-")) if own else workdir
    t = Target(wd, f"atk{os.getpid() % 100000}")
    rows: list[dict] = []
    t_start = time.monotonic()
    try:
        t.connect()
        log(f"daemon up on {t.endpoint()} (robot {t.robot}) after {time.monotonic() - t_start:.1f} s")
        steps = [
            lambda: group_fuzz_submit(t, rng, 100 if quick else 2200),
            lambda: group_fuzz_put(t, rng, 30 if quick else 500),
            lambda: group_absurd(t),
            lambda: group_malformed(t),
            lambda: group_stream(t, 5 if quick else 20, 100 if quick else 2000),
            lambda: group_mode_flood(t, 100 if quick else 1000),
            lambda: group_status_poll(t, 1.5 if quick else 10.0),
            lambda: group_kill(t, quick),
        ]
        for step in steps:
            t0 = time.monotonic()
            r = step()
            r["seconds"] = round(time.monotonic() - t0, 1)
            rows.append(r)
            log(f"{r['group']}: {'ok' if r['ok'] else 'FAILED'} in {r['seconds']} s"
                + "".join(f"\n  ! {f}" for f in r["failures"]) + "".join(f"\n  - {n}" for n in r["notes"]))
            for c in r.get("kills", []):
                log(f"  {'ok ' if c['ok'] else 'BAD'} {c['case']}: {c['outcome']}")
            if not t.running() and r["group"] != "kill":
                log("the daemon exited:\n" + t.output()[-3000:])
                break
    finally:
        t.close()
        if own and all(r["ok"] for r in rows):
            shutil.rmtree(wd, ignore_errors=True)
    return {"quick": quick, "seed": seed, "commit": commit(), "date": time.strftime("%Y-%m-%d"),
            "seconds": round(time.monotonic() - t_start, 1), "ok": bool(rows) and all(r["ok"] for r in rows)
            and len(rows) == 8, "rows": rows, "workdir": None if (own and all(r["ok"] for r in rows)) else str(wd)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="a bounded subset (CI, tests/test_attack.py)")
    ap.add_argument("--seed", type=int, default=15, help="seed of the fuzz cases (default 15)")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    args = ap.parse_args(argv)
    res = run_suite(args.quick, args.seed, log=(lambda s: print(s, file=sys.stderr)) if args.json else print)
    if args.json:
        print(json.dumps(res, indent=1))
    else:
        print()
        print(f"python tools/attack.py{' --quick' if args.quick else ''} --seed {args.seed}  "
              f"(commit {res['commit']}, {res['date']}, {res['seconds']:.0f} s)")
        print(table(res["rows"]))
        print("kill cases:")
        for r in res["rows"]:
            for c in r.get("kills", []):
                print(f"  {'ok ' if c['ok'] else 'BAD'} {c['case']}: {c['outcome']} (expected: {c['expected']})")
        print("all safety properties held" if res["ok"] else f"FAILED (daemon output kept in {res['workdir']})")
    return 0 if res["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
