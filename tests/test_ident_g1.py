"""kpid identify on backend "g1": the excitation runs in real time through the G1 DDS backend
against ``kpid sim-bridge`` (the MuJoCo G1 on loopback), and the fit moves the efficiencies from
the defaults toward the simulated drivers' (0.85 driving, 0.93 back-driven); without --yes, or in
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
                        extra_toml=f'\n[g1]\ndomain_id = {domain}\ninterface = "lo"\ndry_run = {str(dry_run).lower()}\n')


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
    assert ident.n_records > 3000  # ~500 Hz LowState over 8 s
    assert f.efficiency_drive < 0.89 and f.efficiency_back > 0.91, (f.efficiency_drive, f.efficiency_back)
    assert ident.residual_after_nm < ident.residual_before_nm
    assert ident.sim_seed is None
