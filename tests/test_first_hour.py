"""A researcher's first hour with the CLI (issue 12 §3, §6): fast client commands, a readable
``kpid state`` in hold, units in ``kpid status``, a replay that says it takes no commands, a URDF's
stand, ``--log-dir`` created."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from kpid.cli import main

REPO = Path(__file__).resolve().parents[1]
REFERENCE = REPO.parent / "shared" / "reference"
REF_URDF = REFERENCE / "unitree_ros_g1" / "g1_29dof_rev_1_0.urdf"


def test_reading_a_config_and_the_client_commands_do_not_import_the_heavy_libraries():
    """``import kpid.config`` and building the ``kpid status``/``state``/``send``/``mode`` parsers load
    neither qpsolvers (SciPy), Pinocchio, MuJoCo nor numpy (what made each command take seconds)."""
    code = ("import sys, kpid.config, kpid.cli\n"
            "c = kpid.config.load_config()\n"
            "for name in ('status', 'state', 'send', 'mode'):\n"
            "    kpid.cli.build_parser(name)\n"
            "print(','.join(m for m in ('qpsolvers', 'scipy', 'pinocchio', 'mujoco', 'numpy') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=REPO,
                         env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}).stdout.strip()
    assert out == "", f"imported: {out}"


def test_a_config_with_an_unknown_solver_still_fails_loudly(tmp_path):
    """The fast solver check (its package is there) does not let a wrong name through."""
    from kpid.config import load_config
    from kpid.errors import UnknownSolverError
    from kpid.resources import configs_dir

    (tmp_path / "zenoh.json5").write_text((configs_dir() / "zenoh.json5").read_text())
    p = tmp_path / "k.toml"
    p.write_text("[adaptation]\nsolver = 'nosuchsolver'\n")
    with pytest.raises(UnknownSolverError):
        load_config(p)


def _state(mode: str, active: bool, k=(300.0, 300.0, 300.0)):
    from kpid.wire import InteractionState, decode

    hand = {"active": active, "nominal_pos_m": [0, 0, 0], "nominal_quat_wxyz": [1, 0, 0, 0], "reference_pos_m": [0, 0, 0],
            "reference_quat_wxyz": [1, 0, 0, 0], "palm_pos_m": [0.231, 0.252, 0.061], "palm_quat_wxyz": [1, 0, 0, 0],
            "palm_twist": [0] * 6, "wrench_est_world": [3.0, 4.0, 0, 0, 0, 0], "stiffness": [0.0] * 36,
            "stiffness_diag": [*k, 10, 10, 10], "damping": [0.0] * 36, "damping_diag": [0] * 6}
    doc = {"version": 1, "t_ns": 12_500_000_000, "seq": 1, "mode": mode, "contract_id": None, "phase_s": 0.0,
           "progress": 0.0, "hands": {"left": hand, "right": {**hand, "palm_pos_m": [0.231, -0.252, 0.061]}}}
    return decode(json.dumps(doc).encode(), InteractionState)


def test_kpid_state_in_hold_shows_both_palms_and_labels_its_clock():
    """Hold: each palm's position [m], force estimate [N] and stiffness [N/m] (one number when
    isotropic); the time on the simulator's clock, labelled ``sim t``, from the status' sim_t0_ns
    and lag; a real robot: ``t`` since the daemon started."""
    from kpid.commands.state import Clock, format_state
    from kpid.wire import Status

    sim = Clock.from_status(Status(robot="g1", mode="hold", backend="mujoco", model_path="m",
                                   backend_info={"sim_t0_ns": 10_000_000_000, "realtime_lag_ms": 500.0}))
    line = format_state(_state("hold", False), sim)
    assert line.startswith("sim t=2.000s hold -"), line
    assert "left p=(0.231,0.252,0.061)m |F|=5.0N k=300N/m" in line and "right p=(0.231,-0.252,0.061)m" in line
    real = Clock.from_status(Status(robot="g1", mode="hold", backend="g1", model_path="m", uptime_s=2.5), 12_500_000_000)
    assert format_state(_state("hold", False, (300.0, 500.0, 300.0)), real).startswith("t=2.500s hold -")
    assert "k=(300,500,300)N/m" in format_state(_state("hold", False, (300.0, 500.0, 300.0)), real)


def test_kpid_status_names_the_unit_of_every_timing_column():
    from kpid.commands.status import format_status
    from kpid.wire import LoopStatus, Status

    st = Status(robot="g1", mode="hold", backend="mujoco", model_path="m",
                loops={"impedance": LoopStatus(target_rate_hz=500.0, rate_hz=499.0)},
                backend_info={"sim_time_s": 1.0, "realtime_lag_ms": 250.0, "waiting_for": "estimator", "held_s": 0.4})
    text = format_status(st)
    header = next(ln for ln in text.splitlines() if ln.startswith("loop"))
    for col in ("target Hz", "actual Hz", "p50 µs", "p99 µs", "max µs", "late p99 µs", "slack p1 µs", "slack min µs"):
        assert col in header, col
    assert "waiting for the estimator loop" in text and "held 0.40 s in all" in text


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_replay_refuses_contracts_and_mode_commands_saying_so_and_its_uptime_runs(tmp_path, capsys):
    """``kpid send`` and ``kpid mode`` against a replay: refused, the reason says it is a replay (not
    "no daemon answering"); its status' uptime is the time since the replay started; the progress
    line tells where the replay is."""
    zenoh = pytest.importorskip("zenoh")
    from kpid.commands.replay import _Progress, router_config
    from kpid.replay import Replayer
    from kpid.wire.keys import Keys

    log = tmp_path / "run.mcap"
    from kpid.log import McapLogWriter

    with McapLogWriter(log) as w:
        for k in range(5):
            w.write("/interaction_state", 1_000_000_000 + k, {"version": 1, "t_ns": k, "seq": k + 1, "mode": "active",
                                                           "contract_id": "c-1"})
    ep = f"tcp/127.0.0.1:{_free_port()}"
    router = zenoh.open(router_config([ep]))
    robot = f"rf{os.getpid() % 100000}"
    t = [0]
    rp = Replayer(router, Keys.for_robot(robot), [log], speed=0.0, clock=lambda: t[0], sleep=lambda s: None)
    try:
        rp.play()
        t[0] = 2_500_000_000
        common = ["--connect", ep, "--robot", robot]
        assert main(["mode", "hold", *common]) == 1
        out = capsys.readouterr().out
        assert "refused:" in out and "replay" in out and "run.mcap" in out
        contract = REPO / "schemas" / "examples" / "winch_contract.json"
        assert main(["send", str(contract), *common]) == 1
        out = capsys.readouterr().out
        assert "rejected" in out and "a replay accepts no commands" in out
        assert main(["status", "--json", *common]) == 0
        st = json.loads(capsys.readouterr().out)
        assert st["backend"] == "replay" and st["uptime_s"] == pytest.approx(2.5)
        line = _Progress(rp, robot, sys.stderr).line()
        assert "5 states" in line and "mode active" in line and "contract c-1" in line
    finally:
        rp.close()
        router.close()


@pytest.mark.skipif(not REF_URDF.is_file(), reason="needs ../shared/reference (Unitree's URDF)")
def test_kpid_model_times_a_urdfs_stand_like_the_mjcfs(capsys):
    """A URDF gets a stand line too (not silently none): the same physics step and step count as
    kpid's MJCF, so the two timings compare; its pelvis stands at the MJCF's height, stable."""
    assert main(["model", "--json", "--seconds", "0.5"]) == 0
    mjcf = json.loads(capsys.readouterr().out)["stand"]
    assert main(["model", "--json", "--seconds", "0.5", "--model", str(REF_URDF)]) == 0
    urdf = json.loads(capsys.readouterr().out)["stand"]
    assert "error" not in urdf and urdf["meshes_left_out"] > 0
    assert (urdf["steps"], urdf["timestep_s"]) == (mjcf["steps"], mjcf["timestep_s"]) == (1000, 0.0005)
    assert urdf["unstable"] == 0 and abs(urdf["pelvis_height_m"] - mjcf["pelvis_height_m"]) < 0.02


def test_run_creates_a_log_dir_that_does_not_exist_yet_and_refuses_a_file(tmp_path, capsys, monkeypatch):
    """``kpid run --log-dir DIR`` makes DIR (and its parents); a path that is a file is refused
    (exit 2) before anything starts."""
    import kpid.daemon.supervisor as sup_mod

    made = {}

    class Stop(Exception):
        pass

    def fake_init(self, cfg, **kw):
        made["log_dir"] = kw["log_dir"]
        raise Stop

    monkeypatch.setattr(sup_mod.Supervisor, "__init__", fake_init)
    target = tmp_path / "new" / "logs"
    with pytest.raises(Stop):
        main(["run", "--log-dir", str(target), "--duration", "1"])
    assert target.is_dir() and made["log_dir"] == str(target)
    f = tmp_path / "afile"
    f.write_text("x")
    assert main(["run", "--log-dir", str(f), "--duration", "1"]) == 2
    assert "is not a directory" in capsys.readouterr().err
