"""Client side of kpid's Zenoh API: the kpid_client library and the `kpid send/state/status/mode`
commands, against a fake daemon served in-process (a Zenoh router on a free loopback port that
answers with kpid.wire, publishes example states and holds a liveliness token).

Every test uses its own robot name and port; nothing here touches port 7447.
"""

from __future__ import annotations

import copy
import json
import os
import socket
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import pytest
import zenoh

from kpid.wire import Event, Keys, ModeCommand, ModeReply, accept_contract, decode, decode_reference, encode
from kpid.zenoh_session import DaemonUnreachable, connectable, endpoints_from_config, query, open_session

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = REPO / "schemas" / "examples"
sys.path.insert(0, str(REPO / "clients"))  # test the library in this tree, installed or not

import kpid_client  # noqa: E402
from kpid_client import ConnectError, KpidClient, NoReply  # noqa: E402

WINCH = (EXAMPLES / "winch_contract.json").read_bytes()
STATE = json.loads((EXAMPLES / "interaction_state.json").read_text())
STATUS = json.loads((EXAMPLES / "status.json").read_text())


def free_port() -> int:
    """A TCP port free on loopback right now, never kpid's default 7447."""
    while True:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        if port != 7447:
            return port


def unique_robot() -> str:
    return "t" + uuid.uuid4().hex[:12]


def bad_contract() -> bytes:
    """The winch contract with two mistakes the daemon reports by path."""
    c = json.loads(WINCH)
    c["id"] = "winch-bad"
    c["specs"][0]["channels"] = []
    c["specs"][1]["hand"] = "left"
    return json.dumps(c).encode()


class FakeDaemon:
    """Serves kpid's API for one robot on a free port: contract/submit (kpid.wire.accept_contract,
    plus an accepted/rejected Event), status, mode/*, reference/* and contract subscribers, the
    alive token and InteractionStates at ~100 Hz (seq counting up)."""

    def __init__(self, robot: str):
        self.robot = robot
        self.keys = Keys.for_robot(robot)
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.submitted: list[bytes] = []
        self.references: list[tuple[str, bytes]] = []
        self.contracts: list[bytes] = []
        self.mode_commands: list[tuple[str, ModeCommand]] = []
        self.mode = "idle"
        self._lock = threading.Lock()
        cfg = zenoh.Config()
        cfg.insert_json5("mode", '"peer"')  # a router takes 0.5 s to open; clients reach a peer too
        cfg.insert_json5("listen/endpoints", json.dumps([self.endpoint]))
        cfg.insert_json5("connect/endpoints", "[]")
        cfg.insert_json5("scouting/multicast/enabled", "false")
        cfg.insert_json5("scouting/gossip/enabled", "false")
        self.session = zenoh.open(cfg)
        k = self.keys
        self._entities = [
            self.session.declare_queryable(k.contract_submit, self._on_submit),
            self.session.declare_queryable(k.status, self._on_status),
            self.session.declare_queryable(k.mode_any, self._on_mode),
            self.session.declare_subscriber(k.reference_any, self._on_reference),
            self.session.declare_subscriber(k.contract, lambda s: self.contracts.append(s.payload.to_bytes())),
            self.session.liveliness().declare_token(k.alive),
        ]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._publish_states, daemon=True)
        self._thread.start()

    def _on_submit(self, q: zenoh.Query) -> None:
        data = q.payload.to_bytes() if q.payload is not None else b""
        with self._lock:
            self.submitted.append(data)
        _contract, reply = accept_contract(data)
        q.reply(q.key_expr, encode(reply))
        ev = Event(
            kind="accepted" if reply.accepted else "rejected",
            t_ns=time.monotonic_ns(),
            contract_id=reply.id,
            errors=reply.errors,
        )
        self.session.put(self.keys.events, encode(ev))

    def _on_status(self, q: zenoh.Query) -> None:
        st = dict(STATUS, robot=self.robot, mode=self.mode)
        q.reply(q.key_expr, json.dumps(st).encode())

    def _on_mode(self, q: zenoh.Query) -> None:
        cmd = self.keys.parse_mode_command(str(q.key_expr))
        payload = q.payload.to_bytes() if q.payload is not None else b""
        mc = decode(payload, ModeCommand) if payload else ModeCommand()
        self.mode_commands.append((cmd, mc))
        ok, reason = True, None
        if cmd == "enable":
            self.mode = "hold" if self.mode == "idle" else self.mode
        elif cmd == "hold":
            self.mode = "hold"
        elif cmd == "stop":
            self.mode = "idle"
        elif cmd == "reset":
            if self.mode == "fault":
                self.mode = "idle"
            else:
                ok, reason = False, f"not in fault (mode is {self.mode})"
        q.reply(q.key_expr, encode(ModeReply(ok=ok, mode=self.mode, reason=reason)))

    def _on_reference(self, s: zenoh.Sample) -> None:
        with self._lock:
            self.references.append((str(s.key_expr), s.payload.to_bytes()))

    def _publish_states(self) -> None:
        st = copy.deepcopy(STATE)
        pub = self.session.declare_publisher(self.keys.state)
        seq = 0
        while not self._stop.wait(0.01):
            seq += 1
            st["seq"], st["t_ns"] = seq, STATE["t_ns"] + seq * 10_000_000
            pub.put(json.dumps(st).encode())
        pub.undeclare()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        for e in self._entities:
            e.undeclare()
        self.session.close()


@pytest.fixture
def fake():
    d = FakeDaemon(unique_robot())
    yield d
    d.close()


@pytest.fixture
def client(fake):
    with KpidClient(robot=fake.robot, connect=fake.endpoint, timeout=2.0) as k:
        yield k


def wait_for(pred, timeout: float = 2.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.01)
    return pred()


# ----------------------------------------------------------------------------- library


def test_submit_accepted_returns_the_contract_id_and_sends_the_bytes_as_given(client, fake):
    reply = client.submit(WINCH)
    assert reply.accepted and reply.id == "winch-1" and reply.errors == []
    assert fake.submitted == [WINCH]


def test_submit_accepts_a_dict_and_a_str(client, fake):
    assert client.submit(json.loads(WINCH)).accepted
    assert client.submit(WINCH.decode()).accepted
    assert len(fake.submitted) == 2 and json.loads(fake.submitted[0]) == json.loads(WINCH)


def test_submit_rejected_lists_every_problem_by_path(client):
    reply = client.submit(bad_contract())
    assert not reply.accepted and reply.id == "winch-bad"
    paths = {e.path for e in reply.errors}
    assert {"specs[0].channels", "specs[1].hand"} <= paths
    assert all(isinstance(e, kpid_client.FieldError) and e.reason for e in reply.errors)


def test_status_is_the_daemons_status_dict(client, fake):
    st = client.status()
    assert st["robot"] == fake.robot and st["mode"] == "idle"
    assert set(st["loops"]) == {"impedance", "estimator", "adaptation"}


def test_mode_commands_return_the_reply_and_pass_the_reason(client, fake):
    r = client.mode("enable", reason="test start")
    assert (r.ok, r.mode) == (True, "hold")
    assert fake.mode_commands[-1][0] == "enable" and fake.mode_commands[-1][1].reason == "test start"
    r = client.mode("reset")
    assert not r.ok and "not in fault" in r.reason
    with pytest.raises(ValueError):
        client.mode("jump")


def test_state_returns_the_next_state_and_states_iterates_in_order(client, fake):
    st = client.state(timeout=2.0)
    assert st["contract_id"] == "winch-1" and st["hands"]["right"]["active"] is True
    later = client.state(timeout=2.0)
    assert later["seq"] > st["seq"]
    seqs = [s["seq"] for s in client.states(count=5, timeout=2.0)]
    assert len(seqs) == 5 and seqs == sorted(seqs) and len(set(seqs)) == 5


def test_on_event_calls_back_with_the_daemons_events(client):
    got: list[dict] = []
    arrived = threading.Event()

    def on_event(ev):
        got.append(ev)
        arrived.set()

    with client.on_event(on_event):
        time.sleep(0.05)  # let the subscription reach the router
        client.submit(bad_contract())
        assert arrived.wait(2.0)
    assert got[0]["kind"] == "rejected" and got[0]["contract_id"] == "winch-bad"
    assert any(e["path"] == "specs[0].channels" for e in got[0]["errors"])


def test_send_reference_puts_valid_references_with_increasing_seq(client, fake):
    client.send_reference("right", (0.30, -0.22, 0.12), (0.9659258, 0.0, 0.2588190, 0.0), frame="pelvis")
    client.send_reference("right", [0.31, -0.22, 0.12], twist=[0, 0, 0.05, 0, 0, 0])
    assert wait_for(lambda: len(fake.references) == 2)
    refs = [(key, decode_reference(data)) for key, data in fake.references]
    assert [k for k, _ in refs] == [fake.keys.reference_right] * 2
    assert [r.seq for _, r in refs] == [1, 2] and refs[0][1].hand == "right"
    assert refs[1][1].twist == (0.0, 0.0, 0.05, 0.0, 0.0, 0.0)


def test_send_reference_refuses_what_the_daemon_would_drop(client, fake):
    with pytest.raises(ValueError, match="unit quaternion"):
        client.send_reference("left", (0.3, 0.2, 0.1), (1.0, 0.1, 0.0, 0.0))
    with pytest.raises(ValueError):
        client.send_reference("left", (0.3, 0.2), (1.0, 0.0, 0.0, 0.0))
    with pytest.raises(ValueError):
        client.send_reference("middle", (0.3, 0.2, 0.1))
    with pytest.raises(ValueError):
        client.send_reference("left", (0.3, 0.2, 0.1), frame="left_palm")
    time.sleep(0.05)
    assert fake.references == []
    assert client.send_reference("left", (0.3, 0.2, 0.1)) == 1  # a refused target used no seq


def test_put_contract_arrives_on_the_contract_key(client, fake):
    client.put_contract(json.loads(WINCH))
    assert wait_for(lambda: fake.contracts)
    assert json.loads(fake.contracts[0])["id"] == "winch-1"


def test_alive_sees_the_daemons_token_only_for_its_robot(client, fake):
    assert client.alive(timeout=1.0) is True
    with KpidClient(robot=unique_robot(), connect=fake.endpoint) as other:
        assert other.alive(timeout=0.5) is False
    seen = threading.Event()
    with client.on_alive(lambda up: up and seen.set()):
        assert seen.wait(2.0)


def test_no_daemon_for_the_robot_raises_no_reply_naming_the_key(fake):
    with KpidClient(robot="nobody-here", connect=fake.endpoint, timeout=0.5) as k:
        with pytest.raises(NoReply) as exc:
            k.submit(WINCH)
        assert "kpi/nobody-here/contract/submit" in str(exc.value)
        with pytest.raises(NoReply):
            k.state(timeout=0.3)
        with pytest.raises(TimeoutError):  # NoReply is a TimeoutError
            k.status()


def test_nothing_listening_raises_connect_error_naming_the_endpoint():
    ep = f"tcp/127.0.0.1:{free_port()}"
    with pytest.raises(ConnectError) as exc:
        KpidClient(robot=unique_robot(), connect=ep)
    assert ep in str(exc.value)


# ----------------------------------------------------------------------------- endpoints


def test_wildcard_listen_endpoints_become_loopback_and_port_zero_is_dropped():
    assert connectable("tcp/0.0.0.0:7447") == "tcp/127.0.0.1:7447"
    assert connectable("tcp/[::]:7448") == "tcp/[::1]:7448"
    assert connectable("tcp/192.168.1.5:7447") == "tcp/192.168.1.5:7447"
    assert connectable("tcp/127.0.0.1:0") is None


def test_endpoints_come_from_the_zenoh_files_listen_section(tmp_path):
    f = tmp_path / "z.json5"
    f.write_text('{ mode: "router", listen: { endpoints: ["tcp/0.0.0.0:17001", "tcp/127.0.0.1:0"] } }')
    assert endpoints_from_config(f) == ["tcp/127.0.0.1:17001"]
    f.write_text('{ mode: "router", listen: { endpoints: { router: ["tcp/127.0.0.1:17002"], peer: [] } } }')
    assert endpoints_from_config(f) == ["tcp/127.0.0.1:17002"]


def test_shipped_zenoh_config_gives_the_loopback_default():
    assert endpoints_from_config(REPO / "configs" / "zenoh.json5") == ["tcp/127.0.0.1:7447"]


def test_query_without_a_queryable_raises_daemon_unreachable(fake):
    s = open_session([fake.endpoint], key="x")
    try:
        with pytest.raises(DaemonUnreachable) as exc:
            query(s, "kpi/nobody/status", None, 0.3, [fake.endpoint])
    finally:
        s.close()
    assert "kpi/nobody/status" in str(exc.value) and fake.endpoint in str(exc.value)


# ----------------------------------------------------------------------------- the CLI


def kpid(*args: str, stdin: bytes | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "kpid", *args], input=stdin, capture_output=True, timeout=20, cwd=REPO
    )


def at(fake, robot: str | None = None) -> list[str]:
    return ["--robot", robot or fake.robot, "--connect", fake.endpoint, "--timeout", "2"]


def out(p: subprocess.CompletedProcess) -> str:
    return p.stdout.decode()


def err(p: subprocess.CompletedProcess) -> str:
    return p.stderr.decode()


def test_cli_send_accepted(fake):
    p = kpid("send", str(EXAMPLES / "winch_contract.json"), *at(fake))
    assert p.returncode == 0, err(p)
    assert out(p).strip() == "accepted winch-1"
    assert fake.submitted == [WINCH]


def test_cli_send_from_stdin_with_json_output(fake):
    p = kpid("send", "-", "--json", *at(fake), stdin=WINCH)
    assert p.returncode == 0, err(p)
    reply = json.loads(out(p))
    assert reply["accepted"] is True and reply["id"] == "winch-1" and reply["errors"] == []


def test_cli_send_rejected_by_the_daemon_prints_each_path(fake, tmp_path):
    f = tmp_path / "bad.json"
    f.write_bytes(bad_contract())
    p = kpid("send", str(f), "--no-local-check", *at(fake))
    assert p.returncode == 1
    lines = out(p).splitlines()
    assert lines[0] == "rejected:"
    assert any(line.startswith("  specs[0].channels: ") for line in lines)
    assert any(line.startswith("  specs[1].hand: ") for line in lines)
    assert len(fake.submitted) == 1


def test_cli_send_rejects_locally_without_contacting_the_daemon(fake, tmp_path):
    f = tmp_path / "bad.json"
    f.write_bytes(bad_contract())
    p = kpid("send", str(f), *at(fake))
    assert p.returncode == 1
    assert out(p).startswith("rejected")
    assert "  specs[0].channels: " in out(p)
    p = kpid("send", str(f), "--json", *at(fake))
    assert p.returncode == 1 and json.loads(out(p))["accepted"] is False
    time.sleep(0.05)
    assert fake.submitted == []


def test_cli_send_with_no_daemon_exits_1_naming_key_and_endpoint():
    ep = f"tcp/127.0.0.1:{free_port()}"
    p = kpid("send", str(EXAMPLES / "winch_contract.json"), "--robot", "ghost", "--connect", ep, "--timeout", "1")
    assert p.returncode == 1
    assert "kpi/ghost/contract/submit" in err(p) and ep in err(p)
    assert "Traceback" not in err(p) and out(p) == ""


def test_cli_send_with_nobody_serving_the_robot_times_out_with_exit_1(fake):
    p = kpid("send", str(EXAMPLES / "winch_contract.json"), *at(fake, "ghost2")[:-1], "1")
    assert p.returncode == 1
    assert "kpi/ghost2/contract/submit" in err(p) and "within 1 s" in err(p)
    assert "Traceback" not in err(p)


def test_cli_send_missing_file_and_bad_usage(fake):
    p = kpid("send", "/nonexistent/c.json", *at(fake))
    assert p.returncode == 1 and "cannot read" in err(p) and "Traceback" not in err(p)
    assert kpid("send").returncode == 2
    assert kpid("send", "x.json", "--timeout", "-1").returncode == 2


def test_cli_state_prints_count_human_lines(fake):
    p = kpid("state", "--count", "3", *at(fake))
    assert p.returncode == 0, err(p)
    lines = out(p).splitlines()
    assert len(lines) == 3
    line = lines[0]
    assert "active winch-1" in line and "s=3.10s 26%" in line
    assert "right p=(0.405,-0.198,0.149)" in line and "rho=0.82" in line
    assert "crank_radial_axial 7.9N [-,25] k=410 ok" in line  # k along (0,1,0) = K_yy
    assert "left p=" not in line  # the left hand is not active


def test_cli_state_json_lines_parse(fake):
    p = kpid("state", "--json", "--count", "2", *at(fake))
    assert p.returncode == 0, err(p)
    msgs = [json.loads(line) for line in out(p).splitlines()]
    assert len(msgs) == 2 and msgs[1]["seq"] > msgs[0]["seq"]
    assert msgs[0]["hands"]["right"]["stiffness_diag"] == STATE["hands"]["right"]["stiffness_diag"]


def test_cli_state_without_states_exits_1(fake):
    p = kpid("state", "--count", "1", *at(fake, "ghost3")[:-1], "0.5")
    assert p.returncode == 1
    assert "no state" in err(p) and "kpi/ghost3/state" in err(p) and "Traceback" not in err(p)


def test_cli_status_table_and_json(fake):
    p = kpid("status", *at(fake))
    assert p.returncode == 0, err(p)
    text = out(p)
    assert f"robot     {fake.robot}" in text and "mode      idle" in text and "backend   mujoco" in text
    impedance = next(line for line in text.splitlines() if line.startswith("impedance"))
    assert impedance.split() == ["impedance", "500.0", "499.9", "26150", "0", "0", "88", "151", "402", "131", "1650", "1210"]
    assert "versions  kpid 0.1.0" in text
    p = kpid("status", "--json", *at(fake))
    assert p.returncode == 0 and json.loads(out(p))["robot"] == fake.robot


def test_cli_mode_reports_the_new_mode_or_the_refusal(fake):
    p = kpid("mode", "enable", "--reason", "cli test", *at(fake))
    assert p.returncode == 0, err(p)
    assert out(p).strip() == "mode: hold"
    assert fake.mode_commands[-1][1].reason == "cli test"
    p = kpid("mode", "reset", *at(fake))
    assert p.returncode == 1 and out(p).startswith("refused: not in fault")
    p = kpid("mode", "stop", "--json", *at(fake))
    assert p.returncode == 0 and json.loads(out(p)) == {"version": 1, "ok": True, "mode": "idle", "reason": None}
    assert kpid("mode", "jump", *at(fake)).returncode == 2


def test_cli_takes_robot_and_endpoint_from_the_config_files(fake, tmp_path):
    (tmp_path / "z.json5").write_text(
        '{ mode: "router", listen: { endpoints: ["%s"] }, scouting: { multicast: { enabled: false } } }' % fake.endpoint
    )
    (tmp_path / "kpid.toml").write_text(f'robot = "{fake.robot}"\n[zenoh]\nconfig_file = "z.json5"\n')
    p = kpid("status", "--config", str(tmp_path / "kpid.toml"), "--timeout", "2")
    assert p.returncode == 0, err(p)
    assert f"robot     {fake.robot}" in out(p)


# ----------------------------------------------------------------------------- packaging and example


def test_the_library_imports_nothing_of_kpid_msgspec_or_numpy():
    code = (
        "import sys; sys.path.insert(0, %r); import kpid_client; "
        "print(sorted({m.split('.')[0] for m in sys.modules} & {'kpid', 'msgspec', 'numpy'}))"
    ) % str(REPO / "clients")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, timeout=20)
    assert p.returncode == 0, err(p)
    assert out(p).strip() == "[]"


def test_hello_example_submits_and_prints_the_phase(fake):
    env = {**os.environ, "PYTHONPATH": str(REPO / "clients")}
    p = subprocess.run(
        [sys.executable, str(REPO / "clients" / "examples" / "hello.py"), fake.endpoint, fake.robot],
        capture_output=True, timeout=20, env=env,
    )
    assert p.returncode == 0, err(p)
    lines = out(p).splitlines()
    assert lines[0] == "accepted winch-1"
    assert len(lines) == 13 and all("phase   3.10 s" in line for line in lines[1:])
    assert [json.loads(c) for c in fake.submitted] == [json.loads(WINCH)]


def test_teleop_anchors_at_the_measured_palms_submits_a_stream_contract_and_moves_targets_by_keys(client, fake):
    """kpid_client.teleop: the contract (both hands streamed, validated and accepted by kpid's own
    acceptance code in the fake), targets start at the measured palms (world frame, their
    orientation), a key moves the selected hand by step_m, the offset is capped, and q quits
    (plain targets here: no glide, no correction; tests/test_teleop.py covers those)."""
    from kpid_client.teleop import Teleop, TeleopError, teleop_contract

    tele = Teleop(client, step_m=0.02, rate_hz=100.0, max_offset_m=0.05, max_speed_m_s=None, correct=False)
    tele.start()
    assert wait_for(lambda: len(fake.submitted) == 1)
    sub = json.loads(fake.submitted[0])
    assert sub["motions"]["left"]["type"] == sub["motions"]["right"]["type"] == "stream"
    first = {k.rsplit("/", 1)[1]: decode_reference(d) for k, d in fake.references[:2]}
    right0 = STATE["hands"]["right"]["palm_pos_m"]
    assert first["right"].frame == "world" and list(first["right"].pos_m) == pytest.approx(right0)
    assert list(first["right"].quat_wxyz) == pytest.approx(STATE["hands"]["right"]["palm_quat_wxyz"], abs=1e-4)
    n0 = len(fake.references)
    tele.run(keys=["w", "w", "w", "w", "1", "r", "q"])  # right +x four times (capped at 5 cm), left +z
    assert wait_for(lambda: len(fake.references) >= n0 + 12)
    last = {}
    for k, d in fake.references:
        last[k.rsplit("/", 1)[1]] = decode_reference(d)
    assert last["right"].pos_m[0] == pytest.approx(right0[0] + 0.05)  # 4 × 2 cm capped at 5 cm
    assert last["left"].pos_m[2] == pytest.approx(STATE["hands"]["left"]["palm_pos_m"][2] + 0.02)
    c = teleop_contract(["right"])
    assert c["motions"]["left"] is None and {s["hand"] for s in c["specs"]} == {"right"}
    with pytest.raises(ValueError):
        Teleop(client, ["middle"])
    bad = Teleop(client, contract=dict(teleop_contract(), specs=[{"name": "x"}]))
    with pytest.raises(TeleopError) as info:
        bad.start()
    assert info.value.errors  # the rejection's field paths come back
