"""``kpid try``: a contract in the lockstep simulator, with the daemon's acceptance checks and its
mode-and-safety machine, before it goes near a robot."""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import numpy as np
import pytest

from kpid.cli import main
from kpid.config import load_config
from kpid.sim.trycontract import try_contract

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = REPO / "schemas" / "examples"

#: A line faster than the kernel lets a palm go (KPI's lead bound keeps this palm at ~0.5 m/s).
FAST_LINE = {"id": "too-fast", "specs": [],
             "motions": {"right": {"type": "line", "offset_m": [0.25, 0.0, 0.0], "duration_s": 0.2, "frame": "pelvis"}}}
#: The palm-speed limit of the fault tests [m/s]: below what FAST_LINE reaches, far above a hold's.
LOW_PALM_LIMIT = 0.25
#: The line of the low-limit fault tests: an offset line's speed is checked at acceptance against
#: [safety] max_palm_speed_m_s on its minimum-jerk peak (issue 15 §2), so 0.25 m in 1 s (peak
#: 0.47 m/s) is rejected under LOW_PALM_LIMIT...
LIMIT_LINE = {"id": "too-fast", "specs": [],
              "motions": {"right": {"type": "line", "offset_m": [0.25, 0.0, 0.0], "duration_s": 1.0, "frame": "pelvis"}}}


def target_line(cfg, duration_s: float) -> dict:
    """...while the same 0.25 m to an absolute target is not (acceptance does not know where the
    hand starts): the palm-speed fault at run time, the rule these tests compare, still fires.
    The target is 0.25 m ahead (+x, pelvis frame) of where the right palm starts in ``kpid try``."""
    slow = {"id": "probe", "specs": [],
            "motions": {"right": {"type": "line", "offset_m": [0.01, 0.0, 0.0], "duration_s": 1.0, "frame": "pelvis"}}}
    p = try_contract(cfg, json.dumps(slow).encode()).start_palm_pos_m["right"]
    return {"id": "too-fast", "specs": [], "motions": {"right": {
        "type": "line", "target_pos_m": [p[0] + 0.25, p[1], p[2]], "duration_s": duration_s, "frame": "pelvis"}}}


def config_with_palm_limit(d: Path, limit: float) -> Path:
    """configs/sim.toml with ``safety.max_palm_speed_m_s = limit`` (and the Zenoh file it names)."""
    text = (REPO / "configs" / "sim.toml").read_text()
    text, n = re.subn(r"(?m)^max_palm_speed_m_s = [0-9.]+", f"max_palm_speed_m_s = {limit}", text)
    assert n == 1
    # a stream may not be faster than the palm limit (the config refuses it): keep it under
    if re.search(r"(?m)^\[motion\]$", text):
        text = re.sub(r"(?m)^\[motion\]$", f"[motion]\nstream_max_speed_m_s = {0.5 * limit}", text)
    else:
        text += f"\n[motion]\nstream_max_speed_m_s = {0.5 * limit}\n"
    text = text.replace('config_file = "zenoh.json5"', f'config_file = "{REPO / "configs" / "zenoh.json5"}"')
    p = d / "kpid.toml"
    p.write_text(text)
    return p


def test_the_winch_example_runs_and_completes_in_the_winch_scene(capsys):
    """The shipped winch example, in the winch task's scene with its grasp: accepted, applied,
    completed; the force across the handle is reported against its 25 N band."""
    code = main(["try", str(EXAMPLES / "winch_contract.json"), "--task", "winch", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0, out["faults"]
    assert out["accepted"] and out["applied"] and out["completed"] and out["outcome"] == "completed"
    assert out["faults"] == [] and out["mode_at_end"] == "hold"
    spec = {s["name"]: s for s in out["specs"]}["crank_radial_axial"]
    assert spec["force_range"] == [None, 25.0] and spec["samples"] > 100 and 0.0 <= spec["in_band_fraction"] <= 1.0
    assert out["path_error_m"]["right"]["reference_rms"] > 0.0
    assert out["peak_torque_nm"]["right"]["value"] > 0.5 and out["peak_torque_nm"]["right"]["joint"].startswith("right_")
    assert out["task_status"]["metrics"]["revolutions"] > 1.0  # the crank turned
    assert [e["kind"] for e in out["events"]][:3] == ["mode_changed", "applied", "mode_changed"]


def test_a_rejected_contract_lists_every_problem_and_never_runs(tmp_path, capsys):
    bad = json.loads((EXAMPLES / "winch_contract.json").read_text())
    bad["specs"][0]["channels"] = []
    bad["motions"]["right"]["axis"] = [0.0, 2.0, 0.0]
    f = tmp_path / "bad.json"
    f.write_text(json.dumps(bad))
    assert main(["try", str(f)]) == 1
    out = capsys.readouterr().out
    assert out.startswith("rejected winch-1:")
    assert "specs[0].channels" in out and "motions.right.axis" in out
    assert main(["try", str(f), "--json"]) == 1
    d = json.loads(capsys.readouterr().out)
    assert d["accepted"] is False and d["applied"] is False and len(d["errors"]) >= 2 and d["events"] == []


def test_a_hold_in_free_space_runs_to_the_cut_and_reports_the_start_pose(tmp_path, capsys):
    """A hold contract is open-ended: it runs the given --seconds, without a fault, with the palms'
    start positions (pelvis frame) reported; --log and --plot write the run's MCAP and figures."""
    c = tmp_path / "hold.json"
    c.write_text(json.dumps({"id": "h", "motions": {"left": {"type": "hold"}}, "specs": []}))
    log = tmp_path / "try.mcap"
    code = main(["try", str(c), "--seconds", "1", "--json", "--log", str(log), "--plot", str(tmp_path / "fig")])
    out = capsys.readouterr().out
    d = json.loads(out[: out.index("\n")] if "\n" in out.strip() else out)
    assert code == 0 and d["outcome"] == "running" and abs(d["ran_s"] - 1.0) < 0.02
    assert d["start_palm_pos_m"]["left"][1] > 0.05 > -0.05 > d["start_palm_pos_m"]["right"][1]  # left hand on the left
    assert log.stat().st_size > 10_000 and list((tmp_path / "fig").glob("*.png"))


def test_a_line_too_fast_for_the_palm_limit_faults_in_try_exactly_as_in_the_daemon(tmp_path):
    """With safety.max_palm_speed_m_s lowered below what FAST_LINE reaches (the shipped 1.5 m/s is
    out of the arm's reach under KPI's lead bound), the contract faults in ``kpid try`` on the palm
    speed limit, and the daemon's impedance process, run on the same config with the same
    contract (the in-process rig of tests/test_daemon_impedance.py), faults with the same code and
    the same reason."""
    from kpid.daemon import layout as L
    from test_daemon_impedance import Rig, _contract  # tests/ is on sys.path under pytest

    cfg_path = config_with_palm_limit(tmp_path, LOW_PALM_LIMIT)
    cfg = load_config(cfg_path)
    for line in (FAST_LINE, LIMIT_LINE):  # nominal peaks 2.3 and 0.47 m/s: rejected at once
        rejected = try_contract(cfg, json.dumps(line).encode())
        assert not rejected.accepted and rejected.errors[0]["path"] == "motions.right.duration_s", rejected.to_dict()
    fast = target_line(cfg, 1.0)
    rep = try_contract(cfg, json.dumps(fast).encode())
    assert rep.applied and rep.outcome == "fault", rep.to_dict()
    (f,) = rep.faults
    assert f["code"] == "palm speed limit" and f["reason"].startswith("right palm speed")
    assert rep.mode_at_end == "fault"

    rig = Rig("try-fast", config_path=str(cfg_path))
    try:
        rig.set_ctl(auto_enable=1)
        rig.imp.auto_enable = True
        rig.tick(20)
        assert rig.imp.mode == "hold"
        rig.events()
        _contract(rig, fast, 1)
        for _ in range(500):
            rig.tick(1)
            if rig.imp.mode == "fault":
                break
        faults = [e for e in rig.events() if e["kind"] == "fault"]
        assert rig.imp.mode == "fault" and faults, rig.imp.fault_reason
        assert faults[0]["detail"]["code"] == f["code"]
        assert faults[0]["reason"].split(" m/s")[0].rsplit(" ", 1)[0] == f["reason"].split(" m/s")[0].rsplit(" ", 1)[0]
        assert rig.command().get_int("damping") == 1 and rig.command().get_int("daemon_mode") == L.MODE_CODE["fault"]
    finally:
        rig.close()


def test_under_the_shipped_limits_the_same_line_is_slowed_by_the_lead_bound_not_faulted():
    """The shipped limit (1.5 m/s): the lead bound keeps the palm well below it, the line completes."""
    cfg = load_config()
    rep = try_contract(cfg, json.dumps(target_line(cfg, 0.2)).encode())  # FAST_LINE's 0.25 m in 0.2 s
    assert rep.outcome == "completed" and not rep.faults, rep.to_dict()
    assert rep.peak_palm_speed_m_s["right"] < load_config().safety.max_palm_speed_m_s
    assert np.isfinite(rep.path_error_m["right"]["reference_max"])


@pytest.mark.parametrize("args,words", [(["--seconds", "0"], "--seconds"), (["--seed", "-1"], "--seed")])
def test_bad_options_exit_2(args, words, capsys):
    assert main(["try", os.devnull, *args]) == 2
    assert words in capsys.readouterr().err


def test_non_default_loop_rates_run_under_the_same_rules(tmp_path):
    """Rates 250 / 125 / 50 Hz (every period derived from [rates]): a line with a constrained spec
    completes without a fault, and the adaptation reported at 50 Hz while it ran."""
    text = (REPO / "configs" / "sim.toml").read_text()
    for key, hz in (("impedance_hz", 250.0), ("estimator_hz", 125.0), ("adaptation_hz", 50.0)):
        text, n = re.subn(rf"(?m)^{key} = [0-9.]+", f"{key} = {hz}", text)
        assert n == 1
    text = text.replace('config_file = "zenoh.json5"', f'config_file = "{REPO / "configs" / "zenoh.json5"}"')
    (tmp_path / "r.toml").write_text(text)
    cfg = load_config(tmp_path / "r.toml")
    line = {"id": "slow", "motions": {"right": {"type": "line", "offset_m": [0.0, 0.0, 0.05], "duration_s": 2.0}},
            "specs": [{"hand": "right", "direction": {"kind": "tangent"}, "requirement": "tracking", "channels": ["gain"]}]}
    rep = try_contract(cfg, json.dumps(line).encode())
    assert rep.outcome == "completed" and not rep.faults, rep.to_dict()
    n = rep.specs[0]["samples"]
    assert abs(n - 50 * rep.ran_s) <= 3, (n, rep.ran_s)
