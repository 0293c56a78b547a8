"""The figures ``kpid plot`` writes (matplotlib with the Agg backend; PNG).

Per log (:func:`build_figures`): ``path`` (one panel per contract and moving hand, in the world
frame), ``theta`` (stiffness along each spec direction with the configuration's bounds, ρ with
its bounds), ``bands`` (each spec's measured force with its band, one row per spec, its contract
named) and ``wrench`` (estimate against ground truth). Every time axis is the run's, the same in
every figure; contract spans are shaded in turn, and contract changes and faults are vertical
lines. A figure whose streams the log lacks is not drawn: :func:`build_figures` says what is
missing instead (a run that faulted before any contract has no bands figure, for instance).
"""

from __future__ import annotations

import textwrap
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from kpid.plot.paths import WORLD_NOTE, path_axes
from kpid.plot.series import HANDS, LogSeries, SpecSeries
from kpid.plot.timeline import break_gaps, fault_notes, mark

#: At most this many panels in a path figure (a long staged run: the first ones).
MAX_PATH_PANELS = 12


@dataclass
class PlotResult:
    """What :func:`plot_log` wrote, and what it could not draw (one sentence each)."""

    written: list[Path] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)


def time_label(s: LogSeries) -> str:
    if s.clock == "daemon":
        return "time since the log's first record [s]"
    return "simulated time [s]"


def _title(fig, text: str, size: float = 10.0) -> None:
    """A figure title wrapped to the figure's width (never clipped)."""
    width_chars = max(20, int(fig.get_figwidth() * 72 / (0.6 * size)) - 4)
    fig.suptitle("\n".join(textwrap.wrap(text, width_chars)), fontsize=size)


def _foot(fig, lines: list[str], size: float = 7.0) -> None:
    text = [t for t in lines if t]
    if text:
        width_chars = max(20, int(fig.get_figwidth() * 72 / (0.55 * size)) - 4)
        fig.supxlabel("\n".join(w for t in text for w in textwrap.wrap(t, width_chars)), fontsize=size, color="0.3")


def _time_axis(ax, s: LogSeries) -> None:
    ax.set_xlim(0.0, max(s.t_end, 1e-3))


# ----------------------------------------------------------------------------- path


def _path_panels(s: LogSeries) -> tuple[list[tuple[str, str, np.ndarray]], int]:
    """(title, hand, sample mask) per panel, and how many were left out."""
    panels = []
    for sp in s.spans:
        for h in s.hands_moving(sp):
            mask = s.in_span(h, sp)
            if mask.any():
                panels.append((f"{sp.id}: {h} palm ({sp.t0:.1f}–{sp.t1:.1f} s, {sp.end})", h, mask))
    if not panels:
        for h in HANDS:
            if h in s.ref_t and len(s.ref_t[h]):
                panels.append((f"no contract ran: {h} palm, holding", h, s.in_span(h, None)))
    return panels[:MAX_PATH_PANELS], max(0, len(panels) - MAX_PATH_PANELS)


def path_figure(s: LogSeries, stem: str):
    panels, left_out = _path_panels(s)
    if not panels:
        return None
    n = len(panels)
    cols = min(3, n)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(4.8 * cols, 4.4 * rows + 0.8), squeeze=False, layout="constrained")
    for ax, (title, h, mask) in zip(axes.flat, panels):
        path_axes(ax, s.nominal[h][mask], s.conditioned[h][mask], s.palm[h][mask], title)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    _title(fig, f"{stem}: hand paths against the nominal and the conditioned reference")
    more = f"{left_out} more contract panels not drawn" if left_out else ""
    _foot(fig, [WORLD_NOTE + "; drawn on the two axes the path spans most.", fault_notes(s.markers), more])
    return fig


# ----------------------------------------------------------------------------- theta


def _key_colours(specs: list[SpecSeries]) -> dict:
    keys = list(dict.fromkeys(sp.key for sp in specs))
    return {k: f"C{i % 10}" for i, k in enumerate(keys)}


def _stiffness_rows(ax, s: LogSeries, specs: list[SpecSeries], colours: dict, bounds: tuple[float, float],
                    unit: str, source: str) -> None:
    labelled: set = set()
    for sp in specs:
        t, k = break_gaps(sp.t, sp.stiffness)
        lab = None if sp.key in labelled else f"{sp.name} ({sp.hand})"
        labelled.add(sp.key)
        ax.plot(t, k, color=colours[sp.key], lw=1.2, label=lab)
    lo, hi = bounds
    ax.axhline(lo, color="0.3", ls=":", lw=1.0, label=f"bounds [{lo:g}, {hi:g}] {unit} ({source})")
    ax.axhline(hi, color="0.3", ls=":", lw=1.0)
    ax.set_ylabel(f"stiffness [{unit}]")


def theta_figure(s: LogSeries, stem: str):
    from kpid.plot.bounds import theta_bounds

    trans = [sp for sp in s.specs if sp.space != "rotational" and np.isfinite(sp.stiffness).any()]
    rot = [sp for sp in s.specs if sp.space == "rotational" and np.isfinite(sp.stiffness).any()]
    if not trans and not rot and not len(s.theta_t):
        return None
    b = theta_bounds(s.metadata)
    rows = ["trans"] + (["rot"] if rot else []) + (["rho"] if len(s.theta_t) else [])
    fig, axes = plt.subplots(len(rows), 1, figsize=(9, 2.6 * len(rows) + 0.9), sharex=True, squeeze=False,
                             layout="constrained")
    colours = _key_colours(s.specs)
    hands = s.hands_moving() if s.ref_t else list(HANDS)
    for ax, row in zip(axes[:, 0], rows):
        if row == "trans":
            if trans:
                _stiffness_rows(ax, s, trans, colours, b.trans_n_m, "N/m", b.source)
                ax.set_title("translational stiffness along each spec direction", fontsize=9)
            else:
                for h in hands:
                    if h in s.stiffness_diag:
                        for i, c in enumerate("xyz"):
                            t, k = break_gaps(s.theta_t, s.stiffness_diag[h][:, i])
                            ax.plot(t, k, lw=1.0, label=f"{h}: K_{c}{c} (world)")
                lo, hi = b.trans_n_m
                ax.axhline(lo, color="0.3", ls=":", lw=1.0, label=f"bounds [{lo:g}, {hi:g}] N/m ({b.source})")
                ax.axhline(hi, color="0.3", ls=":", lw=1.0)
                ax.set_ylabel("stiffness [N/m]")
                ax.set_title("translational stiffness (no spec ran: the diagonal of K in the world frame)", fontsize=9)
        elif row == "rot":
            _stiffness_rows(ax, s, rot, colours, b.rot_nm_rad, "N·m/rad", b.source)
            ax.set_title("rotational stiffness about each spec axis", fontsize=9)
        else:
            for h in hands:
                if h in s.rho:
                    t, r = break_gaps(s.theta_t, s.rho[h])
                    ax.plot(t, r, lw=1.2, label=f"{h}: ρ")
            lo, hi = b.rho
            ax.axhline(lo, color="0.3", ls=":", lw=1.0, label=f"bounds [{lo:g}, {hi:g}]")
            ax.axhline(hi, color="0.3", ls=":", lw=1.0)
            ax.set_ylim(lo - 0.05, hi + 0.05)
            ax.set_ylabel("reference rate ρ [-]")
            ax.set_title("reference rate ρ (1 = the nominal pace)", fontsize=9)
        _time_axis(ax, s)
        mark(ax, s.spans, s.markers, label_spans=row == rows[0])
        _legend_right(ax)
    axes[-1, 0].set_xlabel(time_label(s))
    _title(fig, f"{stem}: θ — stiffness and reference rate")
    _foot(fig, [fault_notes(s.markers)])
    return fig


# ----------------------------------------------------------------------------- bands


def _band_rows(specs: list[SpecSeries]) -> list[list[SpecSeries]]:
    rows: dict = {}
    for sp in specs:
        rows.setdefault(sp.key, []).append(sp)
    return list(rows.values())


def _unit(sp: SpecSeries) -> str:
    what = "torque" if sp.space == "rotational" else "force"
    unit = "N·m" if sp.space == "rotational" else "N"
    return f"{what}{' norm' if sp.subspace else ''} [{unit}]"


def _legend_right(ax) -> None:
    """The legend outside the axes, on the right (it never hides a line)."""
    ax.legend(fontsize=6, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)


def _draw_band_row(ax, row: list[SpecSeries]) -> None:
    first = row[0]
    data = np.concatenate([sp.force for sp in row])
    data = data[np.isfinite(data)]
    finite_bounds = [b for sp in row for b in (sp.f_min, sp.f_max) if b is not None]
    values = np.concatenate([data, np.asarray(finite_bounds, dtype=float)]) if len(data) or finite_bounds else np.zeros(1)
    lo_v, hi_v = float(values.min()), float(values.max())
    pad = max(0.08 * (hi_v - lo_v), 0.5)
    ylim = (lo_v - pad, hi_v + pad)
    bands_labelled: set[str] = set()
    for k, sp in enumerate(row):
        t, f = break_gaps(sp.t, sp.force)
        ax.plot(t, f, color="tab:blue", lw=1.0, label="measured (the estimate)" if k == 0 else None, zorder=2)
        if not len(sp.t):
            continue
        t0, t1 = float(sp.t[0]), float(sp.t[-1])
        if sp.f_min is None and sp.f_max is None:
            continue
        lo = sp.f_min if sp.f_min is not None else ylim[0]
        hi = sp.f_max if sp.f_max is not None else ylim[1]
        target = sp.f_min is not None and sp.f_min == sp.f_max
        band = f"target {sp.f_min:g}" if target else f"band [{_b(sp.f_min)}, {_b(sp.f_max)}]"
        ax.fill_between([t0, t1], [lo, lo], [hi, hi], color="tab:green", alpha=0.18, lw=0, zorder=1,
                        label=None if band in bands_labelled else band)
        bands_labelled.add(band)
        for bnd in (sp.f_min, sp.f_max):
            if bnd is not None:
                ax.hlines(bnd, t0, t1, color="tab:green", lw=1.0, ls="--", zorder=1.5)
    ax.set_ylim(*ylim)
    ids = list(dict.fromkeys(sp.contract_id for sp in row))
    shown = ", ".join(ids[:3]) + (f" (+{len(ids) - 3})" if len(ids) > 3 else "")
    ax.set_title(f"{first.name} ({first.hand}, {first.requirement}, {first.space}) — contract {shown}", fontsize=8)
    ax.set_ylabel(_unit(first), fontsize=8)


def _b(x) -> str:
    return "−∞" if x is None else f"{x:g}"


def bands_figure(s: LogSeries, stem: str):
    rows = _band_rows(s.specs)
    if not rows:
        return None
    fig, axes = plt.subplots(len(rows), 1, figsize=(9, 1.9 * len(rows) + 1.2), sharex=True, squeeze=False,
                             layout="constrained")
    for k, (ax, row) in enumerate(zip(axes[:, 0], rows)):
        _draw_band_row(ax, row)
        _time_axis(ax, s)
        mark(ax, s.spans, s.markers, label_spans=k == 0)
        _legend_right(ax)
    axes[-1, 0].set_xlabel(time_label(s))
    _title(fig, f"{stem}: force along each spec direction against its band (robot on environment)")
    _foot(fig, ["force and torque are the sensorless estimate; a 2-D subspace's is the norm of the projection",
                fault_notes(s.markers)])
    return fig


# ----------------------------------------------------------------------------- wrench


def wrench_figure(s: LogSeries, stem: str):
    if not len(s.wrench_t):
        return None
    hands = s.hands_moving() if s.spans and s.ref_t else list(HANDS)  # no contract: both hands
    fig, axes = plt.subplots(3, len(hands), figsize=(5.2 * len(hands), 6.4), sharex=True, squeeze=False,
                             layout="constrained")
    for j, h in enumerate(hands):
        for i, c in enumerate("xyz"):
            ax = axes[i, j]
            if s.wrench_true:
                t, w = break_gaps(s.wrench_t, s.wrench_true[h][:, i])
                ax.plot(t, w, lw=1.0, color="k", label="ground truth (simulator)")
            t, w = break_gaps(s.wrench_t, s.wrench_est[h][:, i])
            ax.plot(t, w, lw=1.0, color="tab:blue", label="estimate")
            ax.set_ylabel(f"world f{c} [N]")
            _time_axis(ax, s)
            mark(ax, s.spans, s.markers, label_spans=i == 0)
            if i == 0:
                ax.set_title(f"{h} palm force, robot on environment", fontsize=9)
            if i == 0 and j == len(hands) - 1:
                _legend_right(ax)
        axes[-1, j].set_xlabel(time_label(s))
    _title(fig, f"{stem}: palm force estimate" + (" against ground truth" if s.wrench_true else ""))
    _foot(fig, [fault_notes(s.markers)])
    return fig


# ----------------------------------------------------------------------------- per log


def build_figures(s: LogSeries, label: str = "") -> tuple[dict, list[str]]:
    """The figures of one log, by name (``path``, ``theta``, ``bands``, ``wrench``), and one
    sentence per figure that could not be drawn, saying what the log lacks."""
    stem = label or s.path.stem
    figs: dict = {}
    missing: list[str] = []
    for name, make, why in (
        ("path", path_figure, "no path figure: the log has no /reference records (no control tick was logged)"),
        ("theta", theta_figure, "no θ figure: the log has no /theta or /adaptation records"),
        ("bands", bands_figure, ("no bands figure: no contract with specs ran (no /adaptation records while a "
                                 "contract was running)")),
        ("wrench", wrench_figure, "no wrench figure: the log has no /wrench_estimate records"),
    ):
        fig = make(s, stem)
        if fig is None:
            missing.append(why)
        else:
            figs[name] = fig
    if "wrench" in figs and not s.wrench_true:
        missing.append("wrench figure without ground truth: the log has no /wrench_ground_truth (not simulated)")
    return figs, missing


def plot_log(s: LogSeries, out: Path, label: str = "") -> PlotResult:
    """Write the figures of one log into ``out`` (created); what was written and what is missing."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    stem = label or s.path.stem
    figs, missing = build_figures(s, stem)
    res = PlotResult(missing=missing)
    for name, fig in figs.items():
        res.written.append(_save(fig, out / f"{stem}_{name}.png"))
    return res


def write_figures(s: LogSeries, out: Path, label: str = "") -> list[Path]:
    """Write the per-log figures into ``out``; returns their paths (see :func:`plot_log`)."""
    return plot_log(s, out, label).written


# ----------------------------------------------------------------------------- several logs


def write_comparison(series: list[tuple[str, LogSeries]], out: Path) -> Path | None:
    """Hand paths of several logs side by side (each log's first contract with a moving hand), with
    that hand's tracking stiffness and ρ below (the paper's Fig. traces); None if no log has a path."""
    cols = [(label, s) for label, s in series if s.ref_t]
    if not cols:
        return None
    n = len(cols)
    fig, axes = plt.subplots(2, n, figsize=(5 * n, 8), squeeze=False, gridspec_kw={"height_ratios": [2, 1]},
                             layout="constrained")
    for j, (label, s) in enumerate(cols):
        span = next((sp for sp in s.spans if s.in_span(s.hands_moving(sp)[0], sp).any()), None) if s.spans else None
        h = s.hands_moving(span)[0]
        mask = s.in_span(h, span)
        title = f"{label}: {h} palm" + (f", {span.id}" if span else "")
        path_axes(axes[0, j], s.nominal[h][mask], s.conditioned[h][mask], s.palm[h][mask], title)
        ax = axes[1, j]
        sp = next((x for x in s.specs if x.hand == h and x.requirement == "tracking"
                   and (span is None or x.contract_id == span.id)), None)
        if sp is not None:
            t, k = break_gaps(sp.t, sp.stiffness)
            ax.plot(t, k, color="C3", label=f"k along {sp.name} [N/m]")
        ax.set_ylabel("tracking stiffness [N/m]", fontsize=8)
        ax.set_xlabel(time_label(s))
        _time_axis(ax, s)
        mark(ax, s.spans, s.markers, legend=False)
        if h in s.rho:
            ax2 = ax.twinx()
            t, r = break_gaps(s.theta_t, s.rho[h])
            ax2.plot(t, r, color="C2", label="ρ")
            ax2.set_ylim(-0.05, 1.05)
            ax2.set_ylabel("ρ [-]", fontsize=8)
            ax2.legend(fontsize=6, loc="lower right")
        if sp is not None:
            ax.legend(fontsize=6, loc="upper left")
    _title(fig, "hand paths side by side: " + ", ".join(label for label, _ in cols))
    _foot(fig, [WORLD_NOTE])
    return _save(fig, Path(out) / "comparison.png")


def _save(fig, path: Path) -> Path:
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
