"""Stream core: streamed targets (teleoperation), approached at a bounded step and speed.

Time base: ``t0`` is the kernel time [s] at which the core starts; ``push(t_s, ..., now=)`` and
``stale(t)`` take kernel time, and the phase of ``sample(s)`` is the time since the start,
s = t − t0 (a stream is wall-clock driven: ρ does not slow it down, and the reference
generator samples it at s = t − t0). ``s_end`` is inf.

A target is dropped (``push`` returns the reason, not ``ACCEPTED``) when it is out of order
(its ``seq`` not newer than the last accepted one's, or its time older than the newest
target's), stale (older than ``staleness_s`` at ``now``) or future-dated (later than
``now + future_s``).

An accepted target starts a *segment*: from the reference at ``now`` (r0, R0) straight to the
target, clamped to at most ``max_step_m`` from r0 (a target farther away moves the reference
that far toward it; counted in ``n_limited``). The segment lasts
T = max(interval, |Δp| / max_speed_m_s, |Δθ| / max_rate_rad_s), where interval is the time
since the previous target (at most ``staleness_s``): the reference moves through the stream
one interval behind it, never faster than the bounds, and stops at the (clamped) target, so
it never goes past the newest target (no extrapolation, no overshoot). Before the first push
the core holds the initial pose. ``stale(t)`` is true when the newest target (or, before any
push, the start) is older than ``staleness_s``; the caller then holds.
"""

from __future__ import annotations

import math

import numpy as np

from kpid.kernel.motion.base import (
    _ZERO3,
    MotionCore,
    MotionCoreError,
    MotionSample,
    _Slerp,
    as_positive,
    as_rot,
    as_vec3,
    readonly,
)

_TINY_SPEED = 1e-9  # [m/s]

ACCEPTED = "accepted"
OUT_OF_ORDER = "out_of_order"
STALE = "stale"
FUTURE = "future"
DROP_REASONS = (OUT_OF_ORDER, STALE, FUTURE)


class StreamCore(MotionCore):
    """Streamed palm targets (world frame, SI). See the module docstring for timing and bounds."""

    name = "stream"
    is_stream = True

    def __init__(
        self,
        staleness_s: float,
        pos,
        rot,
        t0: float = 0.0,
        *,
        max_step_m: float = 0.10,
        max_speed_m_s: float = 1.0,
        max_rate_rad_s: float = 3.0,
        future_s: float = 0.02,
    ):
        self.staleness_s = as_positive(staleness_s, "staleness_s")
        self.t0 = float(t0)
        if not math.isfinite(self.t0):
            raise MotionCoreError("t0: must be finite", t0)
        self.configure(max_step_m, max_speed_m_s, max_rate_rad_s, future_s)
        self.s_end = math.inf
        p = as_vec3(pos, "pos")
        R = as_rot(rot, "rot")
        self._t_newest = self.t0  # time of the newest accepted target (the start before any)
        self._seq: int | None = None
        self._have_target = False
        self.n_pushed = 0
        self.n_limited = 0
        self.n_dropped = dict.fromkeys(DROP_REASONS, 0)
        self._segment(self.t0, p, R, p, R, 0.0)

    def configure(self, max_step_m: float, max_speed_m_s: float, max_rate_rad_s: float, future_s: float) -> None:
        """Set the bounds (the ``[motion]`` table's ``stream_*`` keys); applies from the next push."""
        self.max_step_m = as_positive(max_step_m, "max_step_m")
        self.max_speed_m_s = as_positive(max_speed_m_s, "max_speed_m_s")
        self.max_rate_rad_s = as_positive(max_rate_rad_s, "max_rate_rad_s")
        self.future_s = as_positive(future_s, "future_s", allow_zero=True)

    # -- input -------------------------------------------------------------------
    def push(self, t_s: float, pos, rot=None, *, now: float | None = None, seq: int | None = None) -> str:
        """Offer a target sampled at kernel time ``t_s`` [s], received at kernel time ``now``
        (default ``t_s``); ``rot`` None keeps the last rotation; ``seq`` None: not checked.

        Returns ``ACCEPTED``, or the reason it was dropped (``OUT_OF_ORDER``, ``STALE``,
        ``FUTURE``; counted in ``n_dropped``).
        """
        t = float(t_s)
        if not math.isfinite(t):
            raise MotionCoreError("t_s: must be finite", t_s)
        tn = t if now is None else float(now)
        if not math.isfinite(tn):
            raise MotionCoreError("now: must be finite", now)
        p = as_vec3(pos, "pos")
        R = self._R1 if rot is None else as_rot(rot, "rot")
        if (seq is not None and self._seq is not None and seq <= self._seq) or (self._have_target and t < self._t_newest):
            reason = OUT_OF_ORDER
        elif tn - t > self.staleness_s:
            reason = STALE
        elif t - tn > self.future_s:
            reason = FUTURE
        else:
            reason = ACCEPTED
        if reason != ACCEPTED:
            self.n_dropped[reason] += 1
            return reason
        interval = min(t - self._t_newest, self.staleness_s) if self._have_target else 0.0
        # start the segment from the reference now (it never runs ahead of ``now``)
        smp = self.sample(max(tn, self._ts) - self.t0)
        p0, R0 = smp.pos, smp.rot
        d = p - p0
        n = math.sqrt(float(d @ d))
        if n > self.max_step_m:
            p = p0 + d * (self.max_step_m / n)
            n = self.max_step_m
            self.n_limited += 1
        self._segment(max(tn, self._ts), p0, R0, p, R, max(interval, 0.0), n)
        self._t_newest = t
        if seq is not None:
            self._seq = int(seq)
        self._have_target = True
        self.n_pushed += 1
        return ACCEPTED

    def _segment(self, ts: float, p0, R0, p1, R1, interval: float, dist: float = 0.0) -> None:
        self._ts = ts
        self._p0 = p0
        self._R1 = R1
        self._dp = readonly(p1 - p0)
        self._slerp = _Slerp(R0, R1)
        T = max(interval, dist / self.max_speed_m_s, self._slerp.theta / self.max_rate_rad_s)
        self._T = T
        if T > 0.0:
            self._vel = readonly(self._dp / T)
            self._omega = readonly(self._slerp.w / T)
        else:
            self._vel = self._omega = _ZERO3
        self._hold = MotionSample(readonly(np.array(p1, dtype=float)), R1, _ZERO3, _ZERO3)

    def restart_at(self, t0: float) -> None:
        """Move the start to kernel time ``t0`` [s]: a core compiled ahead of its apply (in the
        daemon's gateway) starts its clock when it is applied. Only before any target."""
        t0 = float(t0)
        if self.n_pushed:
            raise MotionCoreError("restart_at: the stream has accepted targets already", self.n_pushed)
        if not math.isfinite(t0):
            raise MotionCoreError("t0: must be finite", t0)
        self.t0 = self._t_newest = self._ts = t0

    def stale(self, t: float) -> bool:
        """True when the newest target is older than ``staleness_s`` at kernel time ``t`` [s]."""
        return (t - self._t_newest) > self.staleness_s

    # -- MotionCore --------------------------------------------------------------
    def _u(self, s: float) -> float:
        if self._T <= 0.0:
            return 1.0
        return (self.t0 + s - self._ts) / self._T

    def sample(self, s: float) -> MotionSample:
        """Reference at phase s = t − t0 [s] (see the module docstring)."""
        u = self._u(s)
        if u >= 1.0:
            return self._hold
        if u <= 0.0:
            return MotionSample(self._p0, self._slerp.R0, _ZERO3, _ZERO3)
        return MotionSample(self._p0 + u * self._dp, self._slerp.at(u), self._vel, self._omega)

    def direction_phase(self, pos, s: float) -> float:  # noqa: ARG002 - a stream's phase is time; its direction is the streamed motion's
        """``s`` (a stream's phase is time; its direction is the streamed motion's)."""
        return s

    def tangent(self, s: float) -> np.ndarray | None:
        """Direction of the streamed motion while it moves (None while holding or still)."""
        u = self._u(s)
        if not (0.0 < u < 1.0):
            return None
        n = math.sqrt(float(self._vel @ self._vel))
        return None if n <= _TINY_SPEED else self._vel / n

    def __repr__(self) -> str:
        return f"StreamCore(t0={self.t0}, newest={self._t_newest}, pushed={self.n_pushed}, dropped={self.n_dropped})"
