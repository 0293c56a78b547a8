"""Who may command the robot: configs/zenoh-robot.json5 (mutual TLS, access control) end to end.

One ``kpid run`` (the simulated G1, no log, its own robot name) for the module, with a test copy
of the robot profile: the shipped file with its listen endpoint moved to a free loopback port and
its certificate paths made relative (``certs/``, resolved against the profile's directory), the
certificates made by tools/make_certs.py into a temporary directory. Clients: plain Zenoh
sessions from the client configs make_certs.py writes (commander, observer, and "stranger", a
certificate of the right CA whose CN has no role), kpid's CLI with ``--zenoh-config`` and
KpidClient(zenoh_config=...).

What a refusal looks like (measured with eclipse-zenoh 1.10): a denied query ends at once with
no reply and no error; a denied put is dropped by the router, the put itself returns normally;
a client without a certificate of the CA cannot open its session. So "refused" is checked on
the daemon's side: no event, no change of mode, no count of a reference.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

zenoh = pytest.importorskip("zenoh")

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tools"))
sys.path.insert(0, str(Path(__file__).resolve().parent))
import make_certs
from test_daemon import free_port, write_config

pytestmark = pytest.mark.skipif(make_certs.openssl_path() is None, reason="needs the openssl command")

EXAMPLES = REPO / "schemas" / "examples"
START_TIMEOUT_S = 150.0
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (str(REPO), str(REPO / "clients"),
                                                                 os.environ.get("PYTHONPATH", "")) if p)}


class SecureDaemon:
    def __init__(self, d: Path):
        self.dir = d
        self.robot = f"s{os.getpid() % 100000}"
        self.prefix = f"kpi/{self.robot}"
        self.port = free_port()
        self.endpoint = f"tls/127.0.0.1:{self.port}"
        certs = d / "certs"
        make_certs.make_certs(certs, hosts=["localhost", "127.0.0.1"], clients=["commander", "observer", "stranger"])
        self.client_cfg = {}
        for name in ("commander", "observer", "stranger"):
            f = d / f"{name}.json5"
            f.write_text(make_certs.client_config_text(certs, name, self.endpoint))
            self.client_cfg[name] = f
        profile = (REPO / "configs" / "zenoh-robot.json5").read_text()
        assert '"tls/0.0.0.0:7447"' in profile and profile.count("\"/etc/kpid/certs/") == 3
        profile = profile.replace('"tls/0.0.0.0:7447"', f'"{self.endpoint}"').replace("\"/etc/kpid/certs/", "\"certs/")
        (d / "zenoh-robot.json5").write_text(profile)
        self.cfg = write_config(d, self.port)
        text = self.cfg.read_text()
        assert 'config_file = "zenoh.json5"' in text
        self.cfg.write_text(text.replace('config_file = "zenoh.json5"', 'config_file = "zenoh-robot.json5"'))
        self.out = open(d / "daemon.out", "w")  # noqa: SIM115 - the daemon writes it until stop()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "kpid", "run", "--config", str(self.cfg), "--robot", self.robot, "--no-log"],
            stdout=self.out, stderr=subprocess.STDOUT, start_new_session=True, cwd=d, env=ENV)
        self.events: list[dict] = []
        self.states: list[dict] = []
        self.session = self.open("commander", wait=True)
        s = self.session
        self._subs = [
            s.declare_subscriber(self.prefix + "/events", lambda m: self.events.append(json.loads(m.payload.to_bytes()))),
            s.declare_subscriber(self.prefix + "/state", lambda m: self.states.append(json.loads(m.payload.to_bytes()))),
        ]
        t_end = time.monotonic() + START_TIMEOUT_S
        while not list(s.liveliness().get(self.prefix + "/alive", timeout=1.0)):
            self.check_running()
            assert time.monotonic() < t_end, "the daemon never declared kpi/<robot>/alive"
            time.sleep(0.2)

    def open(self, name: str, wait: bool = False):
        conf = zenoh.Config.from_file(str(self.client_cfg[name]))
        t_end = time.monotonic() + START_TIMEOUT_S
        while True:
            self.check_running()
            try:
                return zenoh.open(conf)
            except zenoh.ZError:
                if not wait or time.monotonic() > t_end:
                    raise
                time.sleep(0.3)

    def check_running(self) -> None:
        if self.proc.poll() is not None:
            raise RuntimeError(f"kpid run exited with {self.proc.returncode}:\n{self.output()}")

    def output(self) -> str:
        self.out.flush()
        return (self.dir / "daemon.out").read_text()

    def stop(self) -> None:
        if self.session is not None:
            self.session.close()
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(10)
        self.out.close()


def replies(session, key: str, payload: bytes | None = None, timeout: float = 5.0) -> list:
    """(ok payload | None, err payload | None) of every reply to a get on ``key``."""
    out = []
    for r in session.get(key, payload=payload, timeout=timeout):
        out.append((json.loads(r.ok.payload.to_bytes()) if r.ok is not None else None,
                    r.err.payload.to_bytes() if r.err is not None else None))
    return out


def status(d: SecureDaemon) -> dict:
    (st, err), = replies(d.session, d.prefix + "/status", timeout=30.0)
    assert err is None
    return st


class CliResult:
    def __init__(self, returncode: int, stdout: str, stderr: str):
        self.returncode, self.stdout, self.stderr = returncode, stdout, stderr


def kpid_cli(capsys, *args: str) -> CliResult:
    """``kpid ARGS`` in this process (kpid.cli.main, as the console script runs it): its exit
    status and what it printed."""
    from kpid.cli import main

    capsys.readouterr()
    code = main(list(args))
    out = capsys.readouterr()
    return CliResult(code, out.out, out.err)


@pytest.fixture(scope="module")
def daemon(tmp_path_factory):
    d = SecureDaemon(tmp_path_factory.mktemp("kpid-sec"))
    try:
        yield d
    finally:
        d.stop()


def ensure_hold(d: SecureDaemon) -> None:
    """Start a test from hold. A loaded 2-core machine can stall a loop into a fault (and have the
    supervisor restart a process: a reset is refused until it runs again), so retry for 60 s."""
    t_end = time.monotonic() + 60.0
    while (mode := status(d)["mode"]) != "hold":
        cmd = {"fault": "reset", "idle": "enable", "active": "hold"}[mode]
        (rep, _), = replies(d.session, f"{d.prefix}/mode/{cmd}", timeout=60.0)
        if rep["mode"] == "hold":
            return
        assert time.monotonic() < t_end, rep
        time.sleep(1.0)


# ----------------------------------------------------------------------------- tests


def test_the_daemon_says_it_runs_with_client_certificates_and_access_control(daemon):
    """The banner names the profile's protection (TLS with client certificates, access control),
    as the shipped loopback profile's says it is unauthenticated
    (test_the_shipped_profiles_describe_themselves)."""
    t_end = time.monotonic() + 20.0  # the banner follows the ready flag that the alive token waits for
    while "Zenoh security:" not in (out := daemon.output()) and time.monotonic() < t_end:
        time.sleep(0.1)
    assert f"Zenoh on {daemon.endpoint}" in out
    assert "Zenoh security: TLS with client certificates, access control on, default deny" in out


def test_a_client_without_a_certificate_of_the_robots_ca_cannot_connect(daemon, tmp_path):
    """Plain TCP to the port, TLS without a client certificate, and TLS with a certificate (CN
    commander) of another CA: none opens a session."""
    plain = zenoh.Config.from_json5(
        f'{{mode: "client", connect: {{endpoints: ["tcp/127.0.0.1:{daemon.port}"]}}, scouting: {{multicast: {{enabled: false}}}}}}')
    text = daemon.client_cfg["observer"].read_text()
    no_cert = "\n".join(ln for ln in text.splitlines() if "connect_certificate" not in ln and "connect_private_key" not in ln)
    (tmp_path / "nocert.json5").write_text(no_cert)
    make_certs.make_certs(tmp_path / "other", hosts=["127.0.0.1"], clients=["commander"])
    (tmp_path / "other.json5").write_text(make_certs.client_config_text(tmp_path / "other", "commander", daemon.endpoint))
    # the impostor trusts the robot's CA (it can read ca.pem) but its own certificate is not the robot CA's
    impostor = zenoh.Config.from_file(str(tmp_path / "other.json5"))
    impostor.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(daemon.dir / "certs" / "ca.pem")))
    for what, conf in (("plain tcp", plain), ("tls, no client certificate", zenoh.Config.from_file(str(tmp_path / "nocert.json5"))),
                       ("a certificate of another CA", impostor)):
        with pytest.raises(zenoh.ZError, match="Unable to connect"):
            s = zenoh.open(conf)
            s.close()
            pytest.fail(f"{what}: the session opened")
    daemon.check_running()


def test_a_certificate_without_a_role_connects_but_gets_and_reaches_nothing(daemon):
    """CN "stranger" (the right CA, no subject in the profile): no state, no status reply, and its
    mode stop does not reach the daemon."""
    s = daemon.open("stranger")
    try:
        got = []
        sub = s.declare_subscriber(daemon.prefix + "/state", lambda m: got.append(1))
        assert replies(s, daemon.prefix + "/status", timeout=2.0) == []
        assert replies(s, daemon.prefix + "/mode/stop", timeout=2.0) == []
        time.sleep(0.3)
        sub.undeclare()
        assert got == []
    finally:
        s.close()
    assert len(daemon.states) > 0  # the commander's subscription, meanwhile, does get the state


def test_the_observer_reads_state_events_status_and_alive(daemon):
    """The observer gets the 100 Hz state, the daemon's status reply and its alive token."""
    s = daemon.open("observer")
    try:
        got = []
        sub = s.declare_subscriber(daemon.prefix + "/state", lambda m: got.append(json.loads(m.payload.to_bytes())))
        ev = s.declare_subscriber(daemon.prefix + "/events", lambda m: None)  # allowed: declaring it does not fail
        (st, err), = replies(s, daemon.prefix + "/status", timeout=30.0)
        assert err is None and st["robot"] == daemon.robot
        assert len(list(s.liveliness().get(daemon.prefix + "/alive", timeout=10.0))) == 1
        t_end = time.monotonic() + 20.0
        while len(got) < 5 and time.monotonic() < t_end:
            time.sleep(0.05)
        assert len(got) >= 5 and "mode" in got[-1]
        sub.undeclare()
        ev.undeclare()
    finally:
        s.close()


def test_the_observers_submit_contract_reference_and_mode_requests_are_refused(daemon):
    """Submit, mode enable/hold/stop/reset: the queries end with no reply; contract and reference
    puts: dropped. The daemon's mode stays hold, no accepted/rejected event appears, and no
    reference is counted, while the same garbage from the commander is (the checks can fail)."""
    ensure_hold(daemon)
    before = status(daemon)
    winch = (EXAMPLES / "winch_contract.json").read_bytes()
    s = daemon.open("observer")
    n_ev = len(daemon.events)
    try:
        t0 = time.monotonic()
        assert replies(s, daemon.prefix + "/contract/submit", winch, timeout=5.0) == []
        for cmd in ("stop", "enable", "hold", "reset"):
            assert replies(s, f"{daemon.prefix}/mode/{cmd}", b"{}", timeout=5.0) == []
        waited = time.monotonic() - t0
        assert waited < 2.5, f"a refused query ends at once, not at its timeout: {waited:.2f} s for 5 queries"
        s.put(daemon.prefix + "/contract", b"not a contract")
        s.put(daemon.prefix + "/reference/right", b"not a reference")
        pub = s.declare_publisher(daemon.prefix + "/reference/left")
        pub.put(b"not a reference either")
        time.sleep(1.0)
    finally:
        s.close()
    after = status(daemon)
    # none of the observer's commands took: no idle (stop), no active; a fault of the loaded
    # machine (a stalled loop) is the only mode change allowed meanwhile
    assert after["mode"] in ("hold", "fault"), after["mode"]
    assert after["references_invalid"] == before["references_invalid"]
    evs = daemon.events[n_ev:]
    assert not {"accepted", "rejected", "applied"} & {e["kind"] for e in evs}, evs
    assert all((e.get("detail") or {}).get("to") == "fault" for e in evs if e["kind"] == "mode_changed"), evs
    ensure_hold(daemon)
    # the commander's garbage reaches the daemon: a rejected event and a counted bad reference
    daemon.session.put(daemon.prefix + "/contract", b"not a contract")
    daemon.session.put(daemon.prefix + "/reference/right", b"not a reference")
    t_end = time.monotonic() + 10.0
    while "rejected" not in [e["kind"] for e in daemon.events[n_ev:]] and time.monotonic() < t_end:
        time.sleep(0.05)
    assert "rejected" in [e["kind"] for e in daemon.events[n_ev:]]
    assert status(daemon)["references_invalid"] == before["references_invalid"] + 1


def test_the_client_library_tells_an_observer_that_its_command_was_refused(daemon):
    """KpidClient(zenoh_config=observer): status works; submit and mode raise NoReply at once,
    the message naming access control, and the daemon stays in hold."""
    from kpid_client import KpidClient, NoReply

    ensure_hold(daemon)
    with KpidClient(robot=daemon.robot, zenoh_config=daemon.client_cfg["observer"], timeout=10.0) as k:
        assert k.status(timeout=30.0)["mode"] == "hold"
        t0 = time.monotonic()
        with pytest.raises(NoReply, match="access control"):
            k.submit((EXAMPLES / "winch_contract.json").read_bytes())
        with pytest.raises(NoReply, match="access control"):
            k.mode("stop")
        assert time.monotonic() - t0 < 5.0
    assert status(daemon)["mode"] == "hold"


def test_an_observers_wildcard_puts_and_impersonation_do_not_reach_anyone(daemon):
    """Puts on kpi/**, kpi/<robot>/*, kpi/*/contract and ** from the observer reach neither the
    daemon (no rejected event, no bad reference counted) nor the commander; its put on /state
    does not reach the commander's state subscriber, and a queryable it declares on /mode/*
    does not answer the commander's mode query."""
    ensure_hold(daemon)
    before = status(daemon)
    s = daemon.open("observer")
    n_ev = len(daemon.events)
    fake = []
    try:
        fake_q = s.declare_queryable(daemon.prefix + "/mode/*",
                                     lambda q: (fake.append(str(q.key_expr)), q.reply(q.key_expr, b'{"fake": true}')))
        for key in ("kpi/**", f"{daemon.prefix}/*", "kpi/*/contract", f"{daemon.prefix}/reference/*", "**"):
            s.put(key, b"not a contract")
        s.put(daemon.prefix + "/state", b'{"spoofed": true}')
        s.put(daemon.prefix + "/events", b'{"kind": "spoofed"}')
        time.sleep(1.0)
        reps = replies(daemon.session, daemon.prefix + "/mode/hold", b"{}", timeout=30.0)
        fake_q.undeclare()
    finally:
        s.close()
    assert fake == [] and len(reps) == 1 and reps[0][0]["ok"] is True and reps[0][0]["mode"] == "hold", reps
    kinds = [e.get("kind") for e in daemon.events[n_ev:]]
    assert "rejected" not in kinds and "spoofed" not in kinds, kinds
    assert not any("spoofed" in st for st in daemon.states[-200:])
    assert status(daemon)["references_invalid"] == before["references_invalid"]


def test_the_commander_submits_puts_streams_and_commands_through_the_cli_and_the_client(daemon, capsys):
    """With its certificate the commander does everything: ``kpid send/mode --zenoh-config`` (the
    endpoint from the file), KpidClient(zenoh_config=...) submit, mode and a streamed reference;
    the observer's ``kpid status`` and ``kpid state`` work, its ``kpid mode stop`` fails, naming
    access control, and changes nothing."""
    ensure_hold(daemon)
    cc, oc = str(daemon.client_cfg["commander"]), str(daemon.client_cfg["observer"])
    r = kpid_cli(capsys, "status", "--robot", daemon.robot, "--zenoh-config", oc, "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["mode"] == "hold"
    r = kpid_cli(capsys, "state", "--robot", daemon.robot, "--zenoh-config", oc, "--count", "2", "--json")
    assert r.returncode == 0, r.stderr
    assert [json.loads(ln)["mode"] for ln in r.stdout.splitlines()] == ["hold", "hold"], r.stdout
    r = kpid_cli(capsys, "mode", "stop", "--robot", daemon.robot, "--zenoh-config", oc, "--timeout", "5")
    assert r.returncode != 0 and "access control" in r.stderr, (r.returncode, r.stderr)
    assert status(daemon)["mode"] == "hold"
    r = kpid_cli(capsys, "send", str(EXAMPLES / "winch_contract.json"), "--robot", daemon.robot, "--zenoh-config", cc)
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.startswith("accepted winch-1"), r.stdout
    r = kpid_cli(capsys, "mode", "hold", "--robot", daemon.robot, "--zenoh-config", cc)
    # the daemon's answer: hold, or (a loaded machine can stall a loop into a fault) its refusal
    assert (r.returncode == 0 and status(daemon)["mode"] == "hold") or r.stdout.startswith("refused:"), (r.stdout, r.stderr)
    ensure_hold(daemon)

    from kpid_client import KpidClient

    with KpidClient(robot=daemon.robot, zenoh_config=cc, timeout=30.0) as k:
        assert k.endpoints == [daemon.endpoint]
        n_ev = len(daemon.events)
        rep = k.submit((EXAMPLES / "teleop_contract.json").read_bytes())
        assert rep.accepted, rep
        t_end = time.monotonic() + 20.0
        while "applied" not in [e["kind"] for e in daemon.events[n_ev:]] and time.monotonic() < t_end:
            time.sleep(0.05)
        right = k.state(timeout=10.0)["hands"]["right"]
        n0 = status(daemon)["streams"].get("right", {}).get("accepted", 0)
        for _ in range(20):  # 0.4 s at 50 Hz, at the palm (a declared publisher: kpid_client's)
            k.send_reference("right", right["palm_pos_m"], right["palm_quat_wxyz"], frame="world")
            time.sleep(0.02)
        time.sleep(0.2)
        assert status(daemon)["streams"]["right"]["accepted"] > n0
        rep = k.mode("hold")
        assert rep.ok or rep.reason, rep  # the daemon's answer (a refusal names its reason)


def test_bad_zenoh_config_files_fail_naming_the_file_and_the_key(daemon, tmp_path, capsys):
    """--zenoh-config: a missing file, a file naming a missing certificate (the key and the file
    named), the router's own profile instead of a client's: a clear error, no session. The
    client library raises ConfigFileError for the same."""
    from kpid_client import ConfigFileError, KpidClient

    missing = tmp_path / "nope.json5"
    r = kpid_cli(capsys, "status", "--robot", daemon.robot, "--zenoh-config", str(missing))
    assert r.returncode != 0 and str(missing) in r.stderr and "not found" in r.stderr, r.stderr
    text = daemon.client_cfg["observer"].read_text().replace("observer-key.pem", "gone-key.pem")
    (tmp_path / "badkey.json5").write_text(text)
    r = kpid_cli(capsys, "status", "--robot", daemon.robot, "--zenoh-config", str(tmp_path / "badkey.json5"))
    assert r.returncode != 0 and "transport.link.tls.connect_private_key" in r.stderr and "gone-key.pem" in r.stderr, r.stderr
    r = kpid_cli(capsys, "status", "--robot", daemon.robot, "--zenoh-config", str(daemon.dir / "zenoh-robot.json5"))
    assert r.returncode != 0 and "router" in r.stderr and "zenoh-robot.json5" in r.stderr, r.stderr
    with pytest.raises(ConfigFileError, match="nope.json5"):
        KpidClient(robot=daemon.robot, zenoh_config=missing)
    with pytest.raises(ConfigFileError, match="connect_private_key.*gone-key.pem"):
        KpidClient(robot=daemon.robot, zenoh_config=tmp_path / "badkey.json5")


def test_kpid_run_stops_at_once_on_a_missing_certificate(tmp_path):
    """The robot profile naming a router key that does not exist: ``kpid run`` exits non-zero
    before starting anything, naming the key and the file."""
    profile = (REPO / "configs" / "zenoh-robot.json5").read_text().replace("\"/etc/kpid/certs/", "\"certs/")
    (tmp_path / "certs").mkdir()
    for f in ("ca.pem", "router.pem"):
        (tmp_path / "certs" / f).write_text("x")
    (tmp_path / "zenoh-robot.json5").write_text(profile)
    cfg = write_config(tmp_path, free_port())
    cfg.write_text(cfg.read_text().replace('config_file = "zenoh.json5"', 'config_file = "zenoh-robot.json5"'))
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "kpid", "run", "--config", str(cfg), "--no-log", "--duration", "1"],
                       capture_output=True, text=True, env=ENV, timeout=60, check=False)
    assert r.returncode != 0, r.stdout + r.stderr
    assert "transport.link.tls.listen_private_key" in r.stderr and "router-key.pem" in r.stderr, r.stderr
    assert time.monotonic() - t0 < 30.0


def test_make_certs_writes_a_ca_a_router_and_client_certificates(tmp_path):
    """tools/make_certs.py: the files, key modes 0600, the clients' CNs and the router's names,
    all verified against the CA by openssl; an existing set is not overwritten without --force."""
    out = tmp_path / "c"
    r = subprocess.run([sys.executable, str(REPO / "tools" / "make_certs.py"), "--out", str(out), "--host", "g1.local",
                        "--host", "192.168.123.164", "--write-client-configs"], capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stderr
    assert "enable_mtls: true" in r.stdout and str(out / "router.pem") in r.stdout
    for n in ("ca", "router", "commander", "observer"):
        assert (out / f"{n}.pem").is_file()
        assert (out / f"{n}-key.pem").stat().st_mode & 0o777 == 0o600
    ossl = shutil.which("openssl")
    v = subprocess.run([ossl, "verify", "-CAfile", str(out / "ca.pem"), str(out / "router.pem"), str(out / "commander.pem"),
                        str(out / "observer.pem")], capture_output=True, text=True, check=False)
    assert v.returncode == 0, v.stdout + v.stderr
    subj = subprocess.run([ossl, "x509", "-in", str(out / "observer.pem"), "-noout", "-subject"], capture_output=True, text=True, check=False)
    assert "CN" in subj.stdout and "observer" in subj.stdout
    san = subprocess.run([ossl, "x509", "-in", str(out / "router.pem"), "-noout", "-text"], capture_output=True, text=True, check=False)
    assert "DNS:g1.local" in san.stdout and "IP Address:192.168.123.164" in san.stdout
    assert str(out / "commander.pem") in (out / "commander.json5").read_text()
    again = subprocess.run([sys.executable, str(REPO / "tools" / "make_certs.py"), "--out", str(out)],
                           capture_output=True, text=True, check=False)
    assert again.returncode == 1 and "already exist" in again.stderr


def test_the_shipped_profiles_describe_themselves():
    """configs/zenoh.json5 is reported unauthenticated; configs/zenoh-robot.json5 as shipped names
    certificates under /etc/kpid/certs, and reading it where they do not exist is a ConfigError
    naming the first missing one (its key and path)."""
    from kpid.errors import ConfigError
    from kpid.zenoh_session import read_zenoh_config, security_summary

    open_profile = security_summary(read_zenoh_config(REPO / "configs" / "zenoh.json5", "router"))
    assert open_profile.startswith("unauthenticated: no TLS, no access control")
    if Path("/etc/kpid/certs/ca.pem").exists():
        pytest.skip("this machine has /etc/kpid/certs")
    with pytest.raises(ConfigError, match=r"zenoh-robot.json5: transport.link.tls.root_ca_certificate: "
                                          r"file not found: /etc/kpid/certs/ca.pem"):
        read_zenoh_config(REPO / "configs" / "zenoh-robot.json5", "router")
