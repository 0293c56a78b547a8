"""kpid plot: figures from a lockstep run's MCAP log."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from test_runtime import CFG, FreeReach  # noqa: E402

from kpid.cli import main  # noqa: E402
from kpid.log import McapLogWriter  # noqa: E402
from kpid.plot.series import load_series  # noqa: E402
from kpid.runtime.lockstep import Lockstep  # noqa: E402


def _log_run(path: Path, controller: str) -> None:
    with McapLogWriter(path) as log:
        ls = Lockstep(CFG, FreeReach(), controller, log=log, settle_s=0.2)
        ls.run_trial(0)


def test_plot_writes_every_figure_from_a_lockstep_log(tmp_path, capsys):
    a, b = tmp_path / "kpi.mcap", tmp_path / "fixed.mcap"
    _log_run(a, "kpi")
    _log_run(b, "kpi_fixed")
    s = load_series(a)
    assert s.hands_moving() == ["right"]
    # the logged palm path ends near the line's end and the nominal reference is the line
    assert np.linalg.norm(s.nominal["right"][-1] - s.nominal["right"][0]) > 0.08
    assert len(s.specs) == 1 and s.specs[0]["requirement"] == "tracking"
    assert np.isfinite(s.specs[0]["stiffness"]).all()
    out = tmp_path / "fig"
    assert main(["plot", str(a), str(b), "-o", str(out), "--labels", "KPI", "KPI-fixed"]) == 0
    names = {p.name for p in out.glob("*.png")}
    for stem in ("KPI", "KPI-fixed"):
        assert {f"{stem}_path.png", f"{stem}_theta.png", f"{stem}_bands.png", f"{stem}_wrench.png"} <= names
    assert "comparison.png" in names
    assert all(p.stat().st_size > 5000 for p in out.glob("*.png"))


def test_plot_rejects_a_log_without_reference_records(tmp_path, capsys):
    p = tmp_path / "empty.mcap"
    with McapLogWriter(p) as log:
        log.write("/events", 0, {"kind": "fault", "t_ns": 0})
    assert main(["plot", str(p), "-o", str(tmp_path)]) == 1
    assert "no /reference records" in capsys.readouterr().err


def test_ground_truth_at_a_lower_rate_is_put_on_the_estimates_times(tmp_path):
    """The daemon logs ground truth at 100 Hz and estimates at 200 Hz: the series still carries
    the truth, linearly interpolated onto the estimate's times (so `kpid plot` draws it)."""
    p = tmp_path / "daemon_like.mcap"
    with McapLogWriter(p) as log:
        for k in range(201):  # 1 s at 200 Hz
            t = k * 5_000_000
            log.write("/wrench_estimate", t, {"left": [0.0] * 6, "right": [1.0] * 6})
            if k % 2 == 0:  # 100 Hz, a ramp of 10 N/s on fx
                log.write("/wrench_ground_truth", t, {"left": [0.0] * 6, "right": [10.0 * t * 1e-9] + [0.0] * 5})
    s = load_series(p)
    assert s.wrench_true["right"].shape == s.wrench_est["right"].shape == (201, 6)
    np.testing.assert_allclose(s.wrench_true["right"][:, 0], 10.0 * s.wrench_t, atol=1e-9)
