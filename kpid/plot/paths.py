"""The hand-path panel: the palm against the nominal and the conditioned reference, in kpid's world.

Positions are drawn in the world frame of the log (origin at the pelvis, gravity-aligned, x along
the pelvis' heading), on the two world axes the path spans most; the third axis' range is written
in the panel. The nominal reference x*(s) is drawn on top (dashed, black) of the conditioned one
r(ρ) (wide, light), which shares its geometry and only lags it in time, so both stay visible.
"""

from __future__ import annotations

import numpy as np
from matplotlib.ticker import MaxNLocator

#: A panel spans at least this much [m] on each axis (a hold of a few millimetres stays readable).
MIN_SPAN_M = 0.02

AXES = ("x", "y", "z")
AXIS_NOTE = {"x": "forward", "y": "left", "z": "up"}
WORLD_NOTE = "world frame: origin at the pelvis, gravity-aligned (z up), x along the pelvis' heading"


def axis_label(i: int) -> str:
    """``world x [m] (forward), origin at the pelvis``."""
    a = AXES[i]
    return f"world {a} [m] ({AXIS_NOTE[a]}), origin at the pelvis"


def plane_axes(*point_sets: np.ndarray) -> tuple[int, int, int]:
    """The two world axes the points span most (in x, y, z order) and the one left out."""
    pts = [p for p in point_sets if len(p)]
    if not pts:
        return 0, 2, 1
    allp = np.vstack(pts)
    finite = allp[np.all(np.isfinite(allp), axis=1)]
    span = np.ptp(finite, axis=0) if len(finite) else np.zeros(3)
    keep = sorted(np.argsort(-span, kind="stable")[:2].tolist())
    drop = ({0, 1, 2} - set(keep)).pop()
    if span.max() <= 1e-4:  # a point: draw it in the sagittal plane
        keep, drop = [0, 2], 1
    return keep[0], keep[1], drop


def _still(points: np.ndarray) -> bool:
    """The points do not move (a hold: drawn as a marker, a line of zero length is invisible)."""
    fin = points[np.all(np.isfinite(points), axis=1)] if len(points) else points
    return len(fin) > 0 and float(np.ptp(fin, axis=0).max()) < 1e-6


def _min_span(ax, sets, i: int, j: int) -> None:
    pts = np.vstack([p for p in sets if len(p)])
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if not len(pts):
        return
    for axis, setter in ((i, ax.set_xlim), (j, ax.set_ylim)):
        lo, hi = float(pts[:, axis].min()), float(pts[:, axis].max())
        if hi - lo < MIN_SPAN_M:
            mid = 0.5 * (lo + hi)
            setter(mid - MIN_SPAN_M / 2, mid + MIN_SPAN_M / 2)


def path_axes(ax, nominal: np.ndarray, conditioned: np.ndarray, palm: np.ndarray, title: str) -> None:
    """Draw one hand's path (arrays (n, 3), world frame [m]) on ``ax``."""
    i, j, k = plane_axes(nominal, conditioned, palm)
    n = max(len(nominal), len(conditioned), len(palm))
    one = n < 2
    ax.plot(conditioned[:, i], conditioned[:, j], "-", color="tab:orange", lw=4.0, alpha=0.45, zorder=1,
            label="conditioned r(ρ)", marker="o" if one or _still(conditioned) else None, ms=8)
    ax.plot(palm[:, i], palm[:, j], "-", color="tab:blue", lw=1.3, zorder=2, label="hand x",
            marker="o" if one else None, ms=4)
    ax.plot(nominal[:, i], nominal[:, j], "--", color="k", lw=1.0, zorder=3, label="nominal x*",
            marker="x" if one or _still(nominal) else None)
    if len(palm) and np.all(np.isfinite(palm[0])):
        ax.plot([palm[0, i]], [palm[0, j]], "o", color="tab:blue", ms=4, zorder=4, label="hand at the start")
    _min_span(ax, (nominal, conditioned, palm), i, j)
    ax.set_aspect("equal", adjustable="datalim")
    ax.xaxis.set_major_locator(MaxNLocator(5))
    ax.yaxis.set_major_locator(MaxNLocator(6))
    ax.set_xlabel(axis_label(i), fontsize=8)
    ax.set_ylabel(axis_label(j), fontsize=8)
    ax.set_title(title, fontsize=9)
    third = np.concatenate([a[:, k] for a in (nominal, conditioned, palm) if len(a)])
    third = third[np.isfinite(third)]
    if len(third):
        note = f"world {AXES[k]} in [{third.min():+.3f}, {third.max():+.3f}] m"
        if one:
            note += "\n(one sample only)"
        ax.text(0.01, 0.01, note, transform=ax.transAxes, fontsize=6, va="bottom", ha="left", color="0.3")
    ax.legend(fontsize=6, loc="best")
