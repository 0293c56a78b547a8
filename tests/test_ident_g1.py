"""kpid identify on backend "g1": the excitation runs in real time through the G1 DDS backend
against ``kpid sim-bridge`` (the MuJoCo G1 on loopback), and the fit moves the efficiencies from
the defaults toward the simulated drivers' (0.85 driving, 0.92 back-driven on the bridge's robot); without --yes, or in
dry run, it refuses before anything moves."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("cyclonedds")

sys.path.insert(0, str(Path(__file__).parent))
from test_daemon import free_port, write_config  # noqa: E402

from kpid.cli import main  # noqa: E402
from kpid.config import load_config  # noqa: E402


def _cfg(d: Path, domain: int, dry_run: bool) -> Path:
    return write_config(d, free_port(), base="g1.toml",
                        extra_toml=f'\n[g1]\ndomain_id = {domain}\ninterface = "lo"\ndry_run = {str(dry_run).lower()}\n'
                                   "motion_switcher_timeout_s = 30.0\n")  # the bridge may still be starting


def test_identify_refuses_without_yes_and_in_dry_run(tmp_path, capsys):
    cfg = _cfg(tmp_path, 7, dry_run=True)
    assert main(["identify", "--config", str(cfg), "--seconds", "1"]) == 2
    assert "--yes" in capsys.readouterr().err
    assert main(["identify", "--config", str(cfg), "--seconds", "1", "--yes"]) == 1
    assert "dry_run" in capsys.readouterr().err


def test_identify_on_the_g1_backend_against_the_sim_bridge(tmp_path):
    from kpid.ident.identify import identify_on_g1

    domain = 60 + os.getpid() % 150
    out = open(tmp_path / "bridge.out", "w")
    bridge = subprocess.Popen([sys.executable, "-m", "kpid", "sim-bridge", "--domain", str(domain), "--interface", "lo"],
                              stdout=out, stderr=subprocess.STDOUT, start_new_session=True, cwd=tmp_path)
    try:
        time.sleep(1.0)
        cfg = load_config(str(_cfg(tmp_path, domain, dry_run=False)))
        ident = identify_on_g1(cfg, seconds=8.0, state_timeout_s=10.0)
    finally:
        os.killpg(bridge.pid, signal.SIGKILL)
        bridge.wait(10)
    f = ident.fit
    # the robot's state stream was read through the G1 backend for the whole run: ~4,000 LowStates in
    # 8 s on a quiet machine (500 Hz); how many arrive is the machine's rate (a CI run on a slow VM got
    # 2,159), so the bound is 125 Hz; what the data gives, the fit, is asserted below
    assert ident.n_records > 1000
    # closer to the bridge's simulated drivers (the default config's robot: arm means 0.848 / 0.923)
    # than the estimator's defaults (0.9 / 0.9) are: 8 s of real-time data moves both toward them
    from kpid.backend.nonideal import ActuatorNonideal
    from kpid.kernel.estimator import EstimatorParams
    from kpid.motor_order import ARMS

    truth = ActuatorNonideal(load_config().sim)
    d0 = EstimatorParams()
    for fit, default, true in ((f.efficiency_drive, d0.efficiency_drive, truth.eta_drive[ARMS].mean()),
                               (f.efficiency_back, d0.efficiency_back, truth.eta_back[ARMS].mean())):
        assert abs(fit - true) < abs(default - true), (fit, default, true)
    assert ident.residual_after_nm < ident.residual_before_nm
    assert ident.sim_seed is None
