"""Waypoints core: pass through timed poses.

Position: a clamped cubic spline through the start and the waypoint positions at their
times (C², zero velocity at the start and at the last waypoint; it passes through every
waypoint without stopping and may overshoot slightly between closely spaced points).
Orientation: per segment SLERP with a minimum-jerk scaling, so the orientation stops
(zero angular velocity) at every waypoint; a waypoint without a rotation keeps the previous
orientation. World frame, SI; waypoint times are seconds after the core's start (phase).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence

import numpy as np

from kpid.kernel.motion.base import (
    _ZERO3,
    MotionCore,
    MotionCoreError,
    MotionSample,
    _Slerp,
    as_rot,
    as_vec3,
    min_jerk,
    readonly,
)

_TINY_SPEED = 1e-12  # [m per nominal s]
_GRID_DS = 0.01  # phase step of the path grid direction_phase searches [nominal s]
#: Most points of that grid, whatever the path's duration: a longer path gets a coarser grid
#: (600 s, the longest accepted, is one point per 0.15 s, still >= 6 points in the 1 s search
#: window). Bounds the core's construction (issue 15 §1: a 3600 s path built a 360,001-point grid
#: in 3.6 s inside the control tick); evaluated vectorised, 4096 points cost ~1 ms.
GRID_MAX_POINTS = 4096


class WaypointsCore(MotionCore):
    """Start at (start_pos, start_rot) at s = 0 and pass waypoint k at its ``time_s``.

    ``waypoints`` is a sequence of ``(pos (3,), rot (3,3) | None, time_s)``, times strictly
    increasing and > 0. ``s_end`` is the last waypoint's time.
    """

    name = "waypoints"
    def __init__(self, start_pos, start_rot, waypoints: Sequence[tuple]):
        if len(waypoints) == 0:
            raise MotionCoreError("waypoints: must not be empty", waypoints)
        P = [as_vec3(start_pos, "start_pos")]
        R = [as_rot(start_rot, "start_rot")]
        T = [0.0]
        for k, wp in enumerate(waypoints):
            try:
                pos, rot, t = wp
            except (TypeError, ValueError):
                raise MotionCoreError(f"waypoints[{k}]: must be (pos, rot|None, time_s)", wp) from None
            t = float(t)
            if not math.isfinite(t) or t <= T[-1]:
                raise MotionCoreError(
                    f"waypoints[{k}].time_s: must be finite and > the previous time {T[-1]}", t
                )
            P.append(as_vec3(pos, f"waypoints[{k}].pos"))
            R.append(R[-1] if rot is None else as_rot(rot, f"waypoints[{k}].rot"))
            T.append(t)
        self.times = tuple(T)
        self.positions = readonly(np.array(P))
        self.rotations = readonly(np.array(R))  # (n + 1, 3, 3): one array, cheap to ship
        self.s_end = T[-1]
        self._coef = readonly(_clamped_spline(np.array(T), self.positions))  # (nseg, 4, 3)
        self._h = tuple(T[i + 1] - T[i] for i in range(len(T) - 1))
        self._end = MotionSample(self.positions[-1], R[-1], _ZERO3, _ZERO3)
        # the path sampled on a fine phase grid, for direction_phase's nearest-point search
        n = min(GRID_MAX_POINTS, max(2, int(math.ceil(self.s_end / _GRID_DS)) + 1))
        self._grid_s = readonly(np.linspace(0.0, self.s_end, n))
        self._grid_p = readonly(self._positions_at(self._grid_s))
        self._lazy()

    #: The core's state as :mod:`kpid.kernel.motion.codec` ships it (everything else is derived
    #: from it on first use, per segment: a core restored in a control tick costs what it copies).
    STATE = ("times", "positions", "rotations", "s_end", "_coef", "_h", "_end", "_grid_s", "_grid_p")

    def _lazy(self) -> None:
        """Per-segment caches, filled on first use: the tick touches one or two segments, so
        neither building nor restoring the core pays for all 256 of them."""
        self._segs: dict[int, tuple] = {}
        self._slerps: dict[int, _Slerp] = {}

    def _seg(self, i: int) -> tuple:
        """Segment i as (a, b, c, d, 2c, 3d, h), separate read-only arrays (cheap to unpack)."""
        seg = self._segs.get(i)
        if seg is None:
            c = self._coef[i]
            seg = self._segs[i] = (*(readonly(x.copy()) for x in c), readonly(2.0 * c[2]), readonly(3.0 * c[3]),
                                   self._h[i])
        return seg

    def _slerp(self, i: int) -> _Slerp:
        sl = self._slerps.get(i)
        if sl is None:
            sl = self._slerps[i] = _Slerp(self.rotations[i], self.rotations[i + 1])
        return sl

    @property
    def grid_s_list(self) -> list[float]:
        """The phases of the nearest-point search grid [nominal s] (a list; its size is bounded)."""
        return self._grid_s.tolist()

    def _positions_at(self, s: np.ndarray) -> np.ndarray:
        """(n, 3) spline positions at the phases ``s`` (n,), in [0, s_end]: ``sample(s).pos`` for
        all of them at once (cost linear in n, no Python loop)."""
        T = np.asarray(self.times)
        i = np.clip(np.searchsorted(T, s, side="right") - 1, 0, len(self._h) - 1)
        tau = ((s - T[i]) / np.asarray(self._h)[i])[:, None]
        c = self._coef[i]  # (n, 4, 3)
        p = c[:, 0] + tau * (c[:, 1] + tau * (c[:, 2] + tau * c[:, 3]))
        p[s >= self.s_end] = self.positions[-1]
        return p

    def _segment(self, s: float) -> tuple[int, float]:
        i = bisect.bisect_right(self.times, s) - 1
        i = min(max(i, 0), len(self._h) - 1)
        return i, (s - self.times[i]) / self._h[i]

    def _vel(self, s: float) -> np.ndarray:
        i, tau = self._segment(s)
        _, b, _, _, c2, d3, h = self._seg(i)
        return (b + tau * (c2 + tau * d3)) / h

    def sample(self, s: float) -> MotionSample:
        if s >= self.s_end:
            return self._end
        s = max(s, 0.0)
        i, tau = self._segment(s)
        a, b, c, d, c2, d3, h = self._seg(i)
        pos = a + tau * (b + tau * (c + tau * d))
        dpos = (b + tau * (c2 + tau * d3)) * (1.0 / h)
        sl = self._slerp(i)
        sig, dsig = min_jerk(tau)
        return MotionSample(pos, sl.at(sig), dpos, sl.w * (dsig / h))

    def direction_phase(self, pos, s: float) -> float:
        """The nearest point of the path to ``pos`` among the phases in [s − near_window_s, s]:
        the nearest point of the path sampled every 10 ms of phase, refined by projecting onto
        the two grid segments around it (a few µs; the base class's search costs ~170 µs here)."""
        hi = min(max(float(s), 0.0), self.s_end)
        lo = max(0.0, hi - self.near_window_s)
        if hi - lo <= 0.0:
            return hi
        g, gp = self._grid_s, self._grid_p
        i0 = int(g.searchsorted(lo, "left"))
        i1 = int(g.searchsorted(hi, "right"))
        if i1 - i0 < 1:
            return hi
        x = np.asarray(pos, dtype=float)
        d = gp[i0:i1] - x
        d *= d
        k = i0 + int(d.sum(axis=1).argmin())
        x0, x1, x2 = x.tolist()
        a0 = max(k - 1, 0)
        gs = g[a0 : k + 2].tolist()  # the nearest grid point and its neighbours, as floats
        pl = gp[a0 : k + 2].tolist()
        px, py, pz = pl[k - a0]
        best_s, best_d2 = gs[k - a0], (px - x0) ** 2 + (py - x1) ** 2 + (pz - x2) ** 2
        n = len(g)
        for a in (k - 1, k):  # the segments [a, a + 1] on either side of the nearest grid point
            if a < 0 or a + 1 >= n:
                continue
            (ax, ay, az), (bx, by, bz) = pl[a - a0], pl[a + 1 - a0]
            sx, sy, sz = bx - ax, by - ay, bz - az
            L2 = sx * sx + sy * sy + sz * sz
            if L2 <= 0.0:
                continue
            u = ((x0 - ax) * sx + (x1 - ay) * sy + (x2 - az) * sz) / L2
            u = 0.0 if u < 0.0 else (min(u, 1.0))
            d2 = (ax + u * sx - x0) ** 2 + (ay + u * sy - x1) ** 2 + (az + u * sz - x2) ** 2
            if d2 < best_d2:
                best_d2, best_s = d2, gs[a - a0] + u * (gs[a + 1 - a0] - gs[a - a0])
        return min(max(best_s, lo), hi)

    def tangent(self, s: float) -> np.ndarray | None:
        """Unit direction of the position velocity; where the velocity vanishes (the ends),
        the direction of travel just inside the path; None if the path does not translate."""
        s = min(max(s, 0.0), self.s_end)
        v = self._vel(s)
        n = math.sqrt(float(v @ v))
        if n <= _TINY_SPEED:
            i, _ = self._segment(s)
            delta = 1e-4 * self._h[i]
            s2 = s + delta if s + delta < self.s_end else s - delta
            v = self._vel(s2)
            n = math.sqrt(float(v @ v))
            if n <= _TINY_SPEED:
                return None
        return v / n

    def __repr__(self) -> str:
        return f"WaypointsCore({len(self.times) - 1} waypoints, {self.s_end:.3f} s)"


def _clamped_spline(t: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Per-segment cubic coefficients (a, b, c, d), p(τ) = a + bτ + cτ² + dτ³, τ in [0, 1].

    Knot velocities V solve the C² conditions with V_0 = V_n = 0:
    h_i V_{i-1} + 2 (h_{i-1} + h_i) V_i + h_{i-1} V_{i+1} = 3 (h_i Δ_{i-1} + h_{i-1} Δ_i).
    """
    n = len(t) - 1
    h = np.diff(t)
    delta = (P[1:] - P[:-1]) / h[:, None]
    V = np.zeros_like(P)
    if n >= 2:
        # tridiagonal and strictly diagonally dominant (2(h_{i-1} + h_i) > h_i + h_{i-1}): the Thomas
        # algorithm, O(n) and stable without pivoting. (A dense np.linalg.solve of the 255 x 255 system
        # of 256 waypoints took 137 ms on a busy machine: issue 15 §1.)
        m = n - 1
        hl, hr = h[:-1].tolist(), h[1:].tolist()  # h[i-1], h[i] for i = 1..n-1
        rhs = 3.0 * (h[1:, None] * delta[:-1] + h[:-1, None] * delta[1:])  # (m, 3)
        cp = [0.0] * m
        dp = np.empty((m, 3))
        b0 = 2.0 * (hl[0] + hr[0])
        cp[0] = hl[0] / b0 if m > 1 else 0.0
        dp[0] = rhs[0] / b0
        for k in range(1, m):
            a_k = hr[k]  # sub-diagonal A[k, k-1] = h[i]
            den = 2.0 * (hl[k] + hr[k]) - a_k * cp[k - 1]
            cp[k] = hl[k] / den if k < m - 1 else 0.0  # super-diagonal A[k, k+1] = h[i-1]
            dp[k] = (rhs[k] - a_k * dp[k - 1]) / den
        x = dp
        for k in range(m - 2, -1, -1):
            x[k] = dp[k] - cp[k] * x[k + 1]
        V[1:n] = x
    coef = np.empty((n, 4, 3))
    for i in range(n):
        p0, p1 = P[i], P[i + 1]
        m0, m1 = V[i] * h[i], V[i + 1] * h[i]  # tangents in τ units
        coef[i, 0] = p0
        coef[i, 1] = m0
        coef[i, 2] = 3.0 * (p1 - p0) - 2.0 * m0 - m1
        coef[i, 3] = 2.0 * (p0 - p1) + m0 + m1
    return coef
