"""Teleop: `kpid teleop` (its keys in --help) works from kpid's own install, and the hand goes where
the keys say in free space while staying gentle on contact (issue 12, section 5)."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from kpid_client.teleop import KEYS_HELP, MOVES, READY_POSE, Teleop, teleop_contract

from kpid.cli import main
from kpid.config import load_config
from kpid.sim.teleop import OnTable, Press, ReadyPose, measure, summary

REPO = Path(__file__).resolve().parents[1]
CFG = load_config()


class _Reply:
    accepted, errors = True, []


class FakeClient:
    """Records what Teleop sends; its state is whatever the test sets."""

    def __init__(self, palm=(0.2, -0.2, 0.0), quat=(1.0, 0.0, 0.0, 0.0)):
        self.st = {"hands": {h: {"palm_pos_m": list(palm), "palm_quat_wxyz": list(quat),
                                 "wrench_est_world": [0.0] * 6} for h in ("left", "right")}}
        self.sent: list[tuple] = []
        self.callbacks: list = []

    def state(self, timeout=1.0):
        return self.st

    def submit(self, contract, timeout=None):
        self.contract = contract
        return _Reply()

    def send_reference(self, hand, pos, quat, frame="pelvis"):
        self.sent.append((hand, list(pos), list(quat), frame))

    def on_state(self, cb):
        self.callbacks.append(cb)

        class _S:
            def close(s):
                self.callbacks.remove(cb)
        return _S()

    def publish(self):
        for cb in self.callbacks:
            cb(self.st)

    def last(self, hand):
        return next(s for s in reversed(self.sent) if s[0] == hand)


# ----------------------------------------------------------------------------- the command


def test_kpid_teleop_help_lists_every_key(capsys):
    with pytest.raises(SystemExit) as info:
        main(["teleop", "--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert KEYS_HELP in out  # the same text as the client's
    for key in [*MOVES, "1", "2", "h", "0", "x", "q"]:
        assert any(line.strip().startswith(key) or f"/ {key}" in line for line in KEYS_HELP.splitlines()), key


def test_kpid_teleop_without_a_daemon_says_so_and_exits_1(capsys):
    code = main(["teleop", "--connect", "tcp/127.0.0.1:1", "--timeout", "0.3"])
    assert code == 1
    assert "is the daemon running" in capsys.readouterr().err


def test_kpids_install_ships_the_client_and_clients_stays_a_package_of_its_own():
    """`pip install -e .` (the quick start) installs kpid_client with kpid, so `kpid teleop` and
    clients/examples run; clients/pyproject.toml still builds kpid-client alone, needing only zenoh."""
    kpid = tomllib.loads((REPO / "pyproject.toml").read_text())
    assert "clients/kpid_client" in kpid["tool"]["hatch"]["build"]["targets"]["wheel"]["packages"]
    assert (REPO / "clients" / "kpid_client" / "__init__.py").is_file()
    client = tomllib.loads((REPO / "clients" / "pyproject.toml").read_text())
    assert client["project"]["dependencies"] == ["eclipse-zenoh>=1.5,<2"]
    assert client["tool"]["setuptools"]["packages"] == ["kpid_client"]


# ----------------------------------------------------------------------------- the client's targets


def test_the_default_contract_tracks_with_a_10_n_band_and_is_the_published_example():
    import json

    c = teleop_contract()
    assert {s["requirement"] for s in c["specs"]} == {"tracking"}
    assert {tuple(s["force_range"]) for s in c["specs"]} == {(None, 10.0), (-10.0, 10.0)}
    example = json.loads((REPO / "schemas" / "examples" / "teleop_contract.json").read_text())
    assert example["specs"] == c["specs"] and example["motions"] == c["motions"]
    assert {s["requirement"] for s in teleop_contract(requirement="compliant")["specs"]} == {"compliant"}
    with pytest.raises(ValueError):
        teleop_contract(requirement="stiff")


def test_a_key_press_glides_at_the_speed_limit_instead_of_jumping():
    fake = FakeClient()
    tele = Teleop(fake, ["right"], step_m=0.01, rate_hz=50.0, max_speed_m_s=0.1, correct=False)
    tele.start()
    x0 = fake.last("right")[1][0]
    for _ in range(3):
        tele.key("w")
    xs = []
    for _ in range(20):
        tele.tick()
        xs.append(fake.last("right")[1][0] - x0)
    steps = np.diff([0.0, *xs])
    assert steps.max() <= 0.1 / 50 + 1e-12  # 2 mm per tick at 0.1 m/s
    assert xs[-1] == pytest.approx(0.03)  # and it gets there (15 ticks)


def test_the_correction_adds_what_the_palm_lacks_in_free_space_and_freezes_on_contact():
    fake = FakeClient(palm=(0.2, -0.2, 0.0))
    tele = Teleop(fake, ["right"], rate_hz=50.0, correction_1_s=1.0, correction_max_m=0.02)
    tele.start()
    for _ in range(3):
        tele.key("f")  # goal 3 cm down; the (fake) palm stays 1 cm short of it
    fake.st["hands"]["right"]["palm_pos_m"] = [0.2, -0.2, -0.02]
    for _ in range(50):  # 1 s
        fake.publish()
        tele.tick()
    c = tele.correction["right"][2]
    assert -0.02 <= c < -0.005  # integrating the 1 cm it lacks, downward, capped at 2 cm
    assert fake.last("right")[1][2] == pytest.approx(-0.03 + c)
    fake.st["hands"]["right"]["wrench_est_world"] = [0.0, 0.0, -9.0, 0.0, 0.0, 0.0]  # touching something
    for _ in range(50):
        fake.publish()
        tele.tick()
    assert tele.correction["right"][2] == c  # frozen: no wind-up against a contact
    for _ in range(400):  # free again, lacking 1 cm for 8 s: the cap holds
        fake.st["hands"]["right"]["wrench_est_world"] = [0.0] * 6
        fake.publish()
        tele.tick()
    assert tele.correction["right"][2] == pytest.approx(-0.02)
    tele.key("x")  # re-anchoring clears it
    assert tele.correction["right"] == [0.0, 0.0, 0.0]


def test_h_brings_both_hands_to_the_ready_pose_turning_within_the_limit():
    fake = FakeClient(palm=(0.0, -0.24, -0.145), quat=(0.732, -0.068, 0.674, -0.075))
    tele = Teleop(fake, rate_hz=50.0, max_turn_rad_s=0.5, correct=False)
    tele.start()
    tele.key("h")
    q_prev = fake.last("right")[2]
    for _ in range(300):  # 6 s
        tele.tick()
        q = fake.last("right")[2]
        dot = abs(sum(a * b for a, b in zip(q, q_prev)))
        assert 2 * math.acos(min(1.0, dot)) <= 0.5 / 50 + 1e-9
        q_prev = q
    for h in ("left", "right"):
        pos, quat = READY_POSE[h]
        unit = [x / math.sqrt(sum(y * y for y in quat)) for x in quat]
        assert fake.last(h)[1] == pytest.approx(list(pos)) and fake.last(h)[2] == pytest.approx(unit, abs=1e-9)
        assert tele.offset[h] == [0.0, 0.0, 0.0]


def test_the_ready_pose_is_kpids_default_arm_posture():
    """READY_POSE (the client cannot compute kinematics) is where kpid's default posture puts the
    palms on the standing simulated robot: within 5 mm and 0.02 rad."""
    from kpid.kernel.so3 import matrix_to_quat_wxyz
    from kpid.runtime.lockstep import Lockstep

    ls = Lockstep(CFG, ReadyPose(), "kpi")
    ls.step_to(int(0.5e9))
    for h, (pos, quat) in READY_POSE.items():
        palm = ls.kernel.kin.palms[h]
        assert np.linalg.norm(palm.pos - np.asarray(pos)) < 0.005, (h, palm.pos)
        q = matrix_to_quat_wxyz(palm.rot)
        assert 2 * math.acos(min(1.0, abs(float(np.dot(q, quat)) / np.linalg.norm(q)))) < 0.02, (h, q)


# ----------------------------------------------------------------------------- on the simulated robot


def test_in_free_space_the_hand_goes_where_the_keys_say_within_a_centimetre():
    """From the ready pose, three `f` presses (−3 cm z, where the issue saw −0.17 cm) and then three
    `w` presses (+3 cm x): 3 s later the palm is within 1 cm of each commanded offset."""
    run = measure(CFG, ReadyPose(), [Press("fff", 3.0), Press("0", 2.0), Press("www", 3.0)])
    assert not run.faults, run.faults
    rows = summary(run)["rows"]
    for r in (rows[0], rows[2]):
        assert r["error_cm"] < 1.0, r
    assert rows[0]["reached_cm"][2] < -2.0 and rows[2]["reached_cm"][0] > 2.0


def test_on_contact_the_hand_stays_gentle():
    """Pressing 8 cm down into a rigid table: the contract's band (10 N) caps the force: the kernel
    lowers the stiffness instead of pushing harder. The true contact force stays under twice the
    band (the sensorless estimate it acts on is a few newtons off), where plain tracking at the
    stiffness bound (1000 N/m) would push 80 N."""
    run = measure(CFG, OnTable(), [Press("ffffffff", 3.0)])
    assert not run.faults, run.faults
    (r,) = summary(run)["rows"]
    assert r["commanded_cm"][2] == -8.0 and r["reached_cm"][2] > -1.0  # the table stops the hand
    assert 3.0 < r["final_force_n"] < 20.0 and r["max_force_n"] < 20.0, r
