"""kpid plot: figures from kpid's MCAP logs — every log plots, several contracts stay apart, and
the figures carry what a paper needs (legends, units, bands, bounds, frames, one time axis, marks)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from plotlogs import BOX_SPECS, WINCH_SPECS, event, write_run
from test_runtime import CFG, FreeReach

from kpid.cli import main
from kpid.log import McapLogWriter
from kpid.plot.figures import build_figures
from kpid.plot.series import load_series
from kpid.plot.timeline import break_gaps
from kpid.runtime.lockstep import Lockstep


def _log_run(path: Path, controller: str) -> None:
    with McapLogWriter(path) as log:
        ls = Lockstep(CFG, FreeReach(), controller, log=log, settle_s=0.2)
        ls.run_trial(0)


def _close(figs: dict) -> None:
    import matplotlib.pyplot as plt

    for f in figs.values():
        plt.close(f)


def _lines_x(ax) -> list[np.ndarray]:
    """x data of the data lines of ``ax`` (not the vertical or horizontal marks)."""
    out = []
    for ln in ax.get_lines():
        x = np.asarray(ln.get_xdata(), dtype=float)
        if len(x) > 2:
            out.append(x)
    return out


def _vlines(ax) -> list[float]:
    """x of every vertical line drawn with axvline."""
    xs = []
    for ln in ax.get_lines():
        x, y = ln.get_xdata(), ln.get_ydata()
        if len(x) == 2 and x[0] == x[1] and list(y) == [0, 1]:
            xs.append(float(x[0]))
    return xs


# ----------------------------------------------------------------------------- every log plots


def test_plot_writes_every_figure_from_a_lockstep_log(tmp_path, capsys):
    a, b = tmp_path / "kpi.mcap", tmp_path / "fixed.mcap"
    _log_run(a, "kpi")
    _log_run(b, "kpi_fixed")
    s = load_series(a)
    assert s.hands_moving() == ["right"]
    # the logged palm path ends near the line's end and the nominal reference is the line
    assert np.linalg.norm(s.nominal["right"][-1] - s.nominal["right"][0]) > 0.08
    assert [sp.id for sp in s.spans] == ["reach"]
    assert len(s.specs) == 1 and s.specs[0]["requirement"] == "tracking" and s.specs[0].contract_id == "reach"
    assert np.isfinite(s.specs[0]["stiffness"]).all()
    out = tmp_path / "fig"
    assert main(["plot", str(a), str(b), "-o", str(out), "--labels", "KPI", "KPI-fixed"]) == 0
    names = {p.name for p in out.glob("*.png")}
    for stem in ("KPI", "KPI-fixed"):
        assert {f"{stem}_path.png", f"{stem}_theta.png", f"{stem}_bands.png", f"{stem}_wrench.png"} <= names
    assert "comparison.png" in names
    assert all(p.stat().st_size > 5000 for p in out.glob("*.png"))


def test_a_run_that_faulted_before_any_contract_plots_what_it_has_and_says_what_is_missing(tmp_path, capsys):
    """The quick start's second run faulted 2 ms after start: one reference sample per hand, no
    contract, no /adaptation (before, `kpid plot` died with IndexError in the path axes and left
    the folder empty). Now the path (one sample) and the wrench figures are written, exit 0, and
    stderr says there is no bands figure and why; the fault is a vertical line."""
    p = tmp_path / "faulted.mcap"
    with McapLogWriter(p, metadata={"robot": "g1", "backend": "mujoco"}) as log:
        for h in ("left", "right"):
            log.write(f"/reference/{h}", 2_000_000, {"hand": h, "pos_m": [0.25, 0.2, 0.1], "quat_wxyz": [1, 0, 0, 0],
                                                     "nominal_pos_m": [0.25, 0.2, 0.1], "palm_pos_m": [0.25, 0.2, 0.1],
                                                     "contract_id": None})
        log.write("/wrench_estimate", 2_000_000, {"left": [0.0] * 6, "right": [0.0] * 6})
        log.write("/wrench_estimate", 7_000_000, {"left": [1.0] * 6, "right": [0.0] * 6})
        log.write("/events", 4_000_000, event("fault", 4_000_000, None, "LowState is 102.0 ms old (limit 100 ms)"))
    out = tmp_path / "fig"
    assert main(["plot", str(p), "-o", str(out)]) == 0
    err = capsys.readouterr().err
    assert {f.name for f in out.glob("*.png")} == {"faulted_path.png", "faulted_wrench.png"}
    assert "no bands figure" in err and "no θ figure" in err and "faulted.mcap" in err
    s = load_series(p)
    figs, _ = build_figures(s, "faulted")
    assert [m.kind for m in s.markers] == ["fault"]
    ax = figs["wrench"].axes[0]
    assert any(abs(x - 0.002) < 1e-9 for x in _vlines(ax))  # the daemon's clock: from its first record (at 2 ms)
    assert "no contract ran" in figs["path"].axes[0].get_title()
    _close(figs)


def test_a_log_with_nothing_to_draw_says_so_and_exits_1(tmp_path, capsys):
    p = tmp_path / "empty.mcap"
    with McapLogWriter(p) as log:
        log.write("/events", 0, {"kind": "fault", "t_ns": 0})
    assert main(["plot", str(p), "-o", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert "nothing to draw" in err and "no /reference records" in err


def test_kpid_run_plot_writes_the_figures_of_a_faulted_run(tmp_path, capsys):
    """`kpid run --plot` plots a log whose run faulted (its helper, on the run's log parts)."""
    from kpid.commands.run import _plot

    p = write_run(tmp_path / "run.mcap", [(0.0, 0.5, None, None)], faults=((0.3, "estimator silent"),),
                  metadata={"backend": "mujoco"})
    assert _plot([str(p)], str(tmp_path / "fig")) == 0
    assert {"run_path.png", "run_theta.png", "run_wrench.png"} <= {f.name for f in (tmp_path / "fig").glob("*.png")}
    assert "no bands figure" in capsys.readouterr().err
    figs, _ = build_figures(load_series(p), "run")
    for ax in figs["path"].axes:  # a hold: the still reference is a marker, the panel a readable 2 cm at least
        lines = {ln.get_label(): ln for ln in ax.get_lines()}
        assert lines["nominal x*"].get_marker() not in (None, "None", "")
        assert lines["conditioned r(ρ)"].get_marker() not in (None, "None", "")
        assert min(np.ptp(ax.get_xlim()), np.ptp(ax.get_ylim())) >= 0.02 - 1e-9
    assert len(figs["wrench"].axes) == 6  # no contract: both palms
    _close(figs)


# ----------------------------------------------------------------------------- several contracts


@pytest.fixture(scope="module")
def two_contracts(tmp_path_factory) -> Path:
    """winch-0 (0.1–2 s), a hold (2–3 s, the lockstep keeps logging winch's specs there), box-lift-1
    (3–5 s, other spec names and count), then a fault at 4.5 s."""
    p = tmp_path_factory.mktemp("plot") / "two.mcap"
    return write_run(p, [(0.1, 2.0, "winch-0", WINCH_SPECS), (2.0, 3.0, None, None), (3.0, 5.0, "box-lift-1", BOX_SPECS)],
                     faults=((4.5, "estimator silent"),))


def test_specs_are_cut_to_their_contract_and_never_drawn_under_another_contracts_names(two_contracts):
    s = load_series(two_contracts)
    assert [(sp.id, sp.end) for sp in s.spans] == [("winch-0", "completed"), ("box-lift-1", "completed")]
    by = {(sp.contract_id, sp.name): sp for sp in s.specs}
    assert set(by) == {("winch-0", n) for n, *_ in WINCH_SPECS} | {("box-lift-1", n) for n, *_ in BOX_SPECS}
    for sp in s.specs:
        span = next(x for x in s.spans if x.id == sp.contract_id)
        assert span.t0 <= sp.t.min() and sp.t.max() <= span.t1
        assert not np.any(sp.force == 77.0 + sp.index)  # the stale hold records are left out
    figs, _ = build_figures(s, "two")
    rows = figs["bands"].axes
    titles = [ax.get_title() for ax in rows]
    assert len(rows) == len(WINCH_SPECS) + len(BOX_SPECS)
    for ax, title in zip(rows, titles):
        name = title.split(" ")[0]
        cid = "winch-0" if name in {n for n, *_ in WINCH_SPECS} else "box-lift-1"
        assert f"contract {cid}" in title and ("winch-0" in title) != ("box-lift-1" in title)
        span = next(x for x in s.spans if x.id == cid)
        for x in _lines_x(ax):
            fin = x[np.isfinite(x)]
            assert span.t0 - 1e-9 <= fin.min() and fin.max() <= span.t1 + 1e-9, (title, fin.min(), fin.max())
    paths = [ax.get_title() for ax in figs["path"].axes if ax.get_visible()]
    assert any(t.startswith("winch-0: right palm") for t in paths)
    assert any(t.startswith("box-lift-1: right palm") for t in paths)
    _close(figs)


def test_lines_do_not_bridge_the_gap_between_contracts(two_contracts):
    """ρ is logged all along, but a spec's stiffness only while its contract runs; across a gap in
    the samples a line stops (a NaN), it never joins the two sides."""
    t = np.array([0.0, 0.01, 0.02, 0.03, 1.0, 1.01, 1.02])
    tt, yy = break_gaps(t, np.arange(7.0))
    assert np.isnan(yy).sum() == 1 and np.isnan(yy[4]) and tt[3] < tt[4] < tt[5]
    s = load_series(two_contracts)
    figs, _ = build_figures(s, "two")
    theta = figs["theta"].axes[0]
    for ln in theta.get_lines():
        x = np.asarray(ln.get_xdata(), dtype=float)
        if len(x) <= 2:
            continue
        y = np.asarray(ln.get_ydata(), dtype=float)
        ok = np.isfinite(y)
        # no two consecutive finite samples on either side of the hold (2 s .. 3 s)
        segs = [(a, b) for a, b, fa, fb in zip(x[:-1], x[1:], ok[:-1], ok[1:]) if fa and fb]
        assert not any(a < 2.5 < b for a, b in segs), ln.get_label()
    _close(figs)


# ----------------------------------------------------------------------------- what a paper needs


def test_bands_rows_have_a_legend_a_unit_and_the_band_drawn(two_contracts):
    from matplotlib.collections import PolyCollection

    s = load_series(two_contracts)
    figs, _ = build_figures(s, "two")
    rows = {ax.get_title().split(" ")[0]: ax for ax in figs["bands"].axes}
    for name, ax in rows.items():
        assert ax.get_legend() is not None, name
        assert "[N]" in ax.get_ylabel() or "[N·m]" in ax.get_ylabel(), name
    assert rows["wrist_x"].get_ylabel() == "torque [N·m]"
    assert rows["crank_radial_axial"].get_ylabel() == "force norm [N]"  # a 2-D subspace: the norm
    for name in ("crank_radial_axial", "left_squeeze", "right_target"):
        ax = rows[name]
        fills = [c for c in ax.collections if isinstance(c, PolyCollection)]
        assert fills, f"{name}: no band drawn"
        legend = [t.get_text() for t in ax.get_legend().get_texts()]
        assert any(t.startswith(("band", "target")) for t in legend), legend
    legend = [t.get_text() for t in rows["left_squeeze"].get_legend().get_texts()]
    assert "band [25, 40]" in legend and "measured (the estimate)" in legend
    assert "target 5" in [t.get_text() for t in rows["right_target"].get_legend().get_texts()]
    assert not [c for c in rows["crank_tangent"].collections if isinstance(c, PolyCollection)]  # no band
    _close(figs)


def test_theta_figure_draws_the_stiffness_and_rho_bounds(two_contracts):
    s = load_series(two_contracts)
    figs, _ = build_figures(s, "two")
    axes = figs["theta"].axes
    assert [ax.get_ylabel() for ax in axes] == ["stiffness [N/m]", "stiffness [N·m/rad]", "reference rate ρ [-]"]

    def hlines(ax):
        return sorted({float(ln.get_ydata()[0]) for ln in ax.get_lines()
                       if len(ln.get_ydata()) == 2 and list(ln.get_xdata()) == [0, 1]})

    lo, hi = CFG.impedance.kp_trans_bounds_n_m
    assert hlines(axes[0]) == [lo, hi]
    assert hlines(axes[1]) == list(CFG.impedance.kp_rot_bounds_nm_rad)
    assert hlines(axes[2]) == [0.0, 1.0]
    legend = [t.get_text() for t in axes[0].get_legend().get_texts()]
    assert any(t.startswith(f"bounds [{lo:g}, {hi:g}] N/m") for t in legend)
    _close(figs)


def test_the_nominal_reference_is_drawn_on_top_of_the_conditioned_one_and_axes_name_frame_and_origin(two_contracts):
    s = load_series(two_contracts)
    figs, _ = build_figures(s, "two")
    ax = figs["path"].axes[0]
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    nom, cond = lines["nominal x*"], lines["conditioned r(ρ)"]
    assert nom.get_zorder() > cond.get_zorder() and nom.get_linestyle() == "--"
    assert cond.get_linewidth() > nom.get_linewidth()
    for label in (ax.get_xlabel(), ax.get_ylabel()):
        assert label.startswith("world ") and "[m]" in label and "origin at the pelvis" in label
    # the winch circle is in the x–z plane: drawn on x and z, y's range written in the panel
    assert ax.get_xlabel().startswith("world x") and ax.get_ylabel().startswith("world z")
    assert any(t.get_text().startswith("world y in [") for t in ax.texts)
    _close(figs)


def test_every_time_figure_shares_the_runs_time_axis_and_marks_contract_changes_and_faults(two_contracts):
    s = load_series(two_contracts)
    figs, _ = build_figures(s, "two")
    lims = {name: [tuple(ax.get_xlim()) for ax in fig.axes if ax.get_visible()]
            for name, fig in figs.items() if name != "path"}
    assert set(lims) == {"theta", "bands", "wrench"}
    every = {lim for v in lims.values() for lim in v}
    assert every == {(0.0, s.t_end)}
    for name in ("theta", "bands", "wrench"):
        ax = figs[name].axes[0]
        xs = _vlines(ax)
        for t in (0.1, 2.0, 3.0, 4.5):  # winch applied, completed, box-lift applied, the fault
            assert any(abs(x - t) < 1e-6 for x in xs), (name, t, xs)
        legend = [t.get_text() for a in figs[name].axes if a.get_legend() for t in a.get_legend().get_texts()]
        assert {"contract applied", "fault"} <= set(legend), (name, legend)
    _close(figs)


def test_no_title_or_label_is_clipped_even_with_a_long_label(two_contracts):
    s = load_series(two_contracts)
    figs, _ = build_figures(s, "a-rather-long-log-name-kpid-g1-20261217-193426-32504-000-winch-then-box")
    for name, fig in figs.items():
        fig.canvas.draw()
        r = fig.canvas.get_renderer()
        box = fig.bbox
        texts = [fig._suptitle, fig._supxlabel] + [t for ax in fig.axes if ax.get_visible()
                                                    for t in (ax.title, ax.xaxis.label, ax.yaxis.label)]
        for t in texts:
            if t is None or not t.get_text():
                continue
            e = t.get_window_extent(r)
            assert e.x0 >= box.x0 - 1 and e.x1 <= box.x1 + 1 and e.y0 >= box.y0 - 1 and e.y1 <= box.y1 + 1, \
                (name, t.get_text()[:60], e, box)
    _close(figs)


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
