"""Excitation trajectory for actuator identification: slow, smooth joint-space multi-sines with dwells.

Every arm joint (7 per arm, both arms, G1 motor order within an arm) follows

    q_j(t) = c_j + Σ_k A_jk sin(ω_jk s(t) + φ_jk)          [rad]

in a *warped* time ``s(t)`` that stops periodically: within each period ``P = dwell_period_s``
the robot first holds still for ``dwell_fraction·P`` (``ds/dt = 0``), then moves with
``ds/dt = w(u) = 1 − cos 2πu`` (``u`` from 0 to 1 over the moving part; C¹: ``w`` and ``dw/dt``
vanish where motion starts and stops). Averaged over the moving part ``w = 1``, so ``s`` advances
by the moving time. This visits, under the arm's own gravity load,

- **standstill** (the dwells, at a new pose each time): the transmission is at the mean of its
  two efficiency factors and friction is in its stiction band;
- **both power directions**: each joint rises against gravity (motor driving) and lowers with it
  (motor back-driven) as the multi-sine swings;
- a range of speeds up to ``max_speed_rad_s``.

Centres ``c`` and half-ranges are given for the left arm (shoulder roll out from the body, elbow
bent) and mirrored for the right arm (roll and yaw joints change sign); the multi-sine amplitudes
are scaled so that ``Σ_k |A_jk| ≤ half_range_j`` (the trajectory never leaves
``c_j ± half_range_j``) and so that the peak joint speed, ``max(w) Σ_k |A_jk| ω_jk = 2 Σ_k |A_jk| ω_jk``,
is at most ``max_speed_rad_s``. Frequencies are distinct per joint (``base_freq_hz`` times a
joint-specific set of harmonics), phases come from ``seed``: the joints are not moved in lockstep,
so their friction and gravity terms do not stay collinear in the fit.

:meth:`Excitation.check_limits` verifies the box against a robot's joint limits with a margin.
Pure and deterministic: :meth:`Excitation.sample` maps times [s] to (q, q̇, q̈) arrays.
"""

from __future__ import annotations

import math

import msgspec
import numpy as np

from kpid.kernel.types import HANDS, N_ARM

__all__ = ["ExcitationParams", "Excitation", "MIRROR_SIGNS", "ExcitationError"]

#: Sign that maps a left-arm joint angle to the mirrored right-arm one (roll and yaw joints flip).
MIRROR_SIGNS: tuple[float, ...] = (1.0, -1.0, -1.0, 1.0, -1.0, 1.0, -1.0)

# Left arm: shoulder pitch, roll, yaw, elbow, wrist roll, pitch, yaw [rad].
_CENTRE = (-0.25, 0.45, 0.0, 0.75, 0.0, 0.0, 0.0)
_HALF = (0.6, 0.25, 0.5, 0.55, 0.8, 0.6, 0.6)
# Harmonic numbers per joint (of base_freq_hz): distinct sets so no two joints move alike.
_HARMONICS = ((1, 3, 7), (2, 5, 9), (1, 4, 11), (3, 6, 8), (2, 7, 12), (3, 5, 10), (1, 6, 13))


class ExcitationError(ValueError):
    """The excitation does not fit the robot (a joint box outside its limits, with margin)."""


class ExcitationParams(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Shape of the excitation. Units SI: rad, rad/s, Hz, s.

    ``centre_rad`` / ``half_range_rad``: per left-arm joint (mirrored for the right arm).
    ``base_freq_hz``: fundamental of the multi-sine in warped time; ``harmonics``: per joint the
    multiples of it. ``max_speed_rad_s``: peak joint speed (amplitudes shrink to respect it).
    ``dwell_period_s`` / ``dwell_fraction``: one hold-then-move cycle and its still part.
    ``seed``: phases.
    """

    centre_rad: tuple[float, ...] = _CENTRE
    half_range_rad: tuple[float, ...] = _HALF
    base_freq_hz: float = 0.04
    harmonics: tuple[tuple[int, ...], ...] = _HARMONICS
    max_speed_rad_s: float = 1.0
    dwell_period_s: float = 3.0
    dwell_fraction: float = 0.3
    seed: int = 0

    def __post_init__(self):
        for name in ("centre_rad", "half_range_rad"):
            v = getattr(self, name)
            if len(v) != N_ARM or not all(math.isfinite(x) for x in v):
                raise ValueError(f"{name}: must be 7 finite numbers, got {v!r}")
        if any(x <= 0.0 for x in self.half_range_rad):
            raise ValueError(f"half_range_rad: must be > 0, got {self.half_range_rad!r}")
        if len(self.harmonics) != N_ARM or any(len(h) == 0 or any(int(k) < 1 for k in h) for h in self.harmonics):
            raise ValueError(f"harmonics: must be 7 non-empty lists of integers >= 1, got {self.harmonics!r}")
        for name in ("base_freq_hz", "max_speed_rad_s", "dwell_period_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name}: must be finite and > 0, got {v!r}")
        if not 0.0 <= self.dwell_fraction < 1.0:
            raise ValueError(f"dwell_fraction: must be in [0, 1), got {self.dwell_fraction!r}")


class Excitation:
    """The excitation of both arms (see the module docstring).

    ``centre[hand]``, ``half_range[hand]``: (7,) box per arm [rad]; ``amp[hand]``, ``omega[hand]``,
    ``phase[hand]``: (7, K) multi-sine terms (K = the longest harmonic set; unused terms have A = 0).
    """

    def __init__(self, params: ExcitationParams | None = None):
        self.params = p = params if params is not None else ExcitationParams()
        rng = np.random.default_rng(np.random.SeedSequence(entropy=int(p.seed), spawn_key=(7,)))
        n_k = max(len(h) for h in p.harmonics)
        sign = np.asarray(MIRROR_SIGNS)
        c_left = np.asarray(p.centre_rad, dtype=float)
        half = np.asarray(p.half_range_rad, dtype=float)
        self.centre = {"left": c_left, "right": c_left * sign}
        self.half_range = {"left": half.copy(), "right": half.copy()}
        self.amp, self.omega, self.phase = {}, {}, {}
        for h in HANDS:
            amp = np.zeros((N_ARM, n_k))
            om = np.zeros((N_ARM, n_k))
            for j, harm in enumerate(p.harmonics):
                k = np.asarray(harm, dtype=float)
                om[j, : len(k)] = 2.0 * math.pi * p.base_freq_hz * k
                a = 1.0 / k  # a falling spectrum: slow, large swings, small fast ripple
                a *= half[j] / a.sum()  # Σ|A| = half range
                v_peak = 2.0 * float(np.sum(a * om[j, : len(k)]))  # max(w) = 2
                if v_peak > p.max_speed_rad_s:
                    a *= p.max_speed_rad_s / v_peak
                amp[j, : len(k)] = a
            self.amp[h], self.omega[h] = amp, om
            self.phase[h] = rng.uniform(0.0, 2.0 * math.pi, (N_ARM, n_k))

    # -- time warp ------------------------------------------------------------------------------

    def warp(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(s, ds/dt, d²s/dt²) at times ``t`` [s] (arrays of t's shape). ``s(t) = 0`` for t ≤ 0."""
        p = self.params
        t = np.maximum(np.asarray(t, dtype=float), 0.0)
        period, hold = p.dwell_period_s, p.dwell_fraction * p.dwell_period_s
        move = period - hold
        n = np.floor(t / period)
        tau = t - n * period
        u = np.clip((tau - hold) / move, 0.0, 1.0)
        moving = tau > hold
        two_pi = 2.0 * math.pi
        s = n * move + move * (u - np.sin(two_pi * u) / two_pi)
        w = np.where(moving, 1.0 - np.cos(two_pi * u), 0.0)
        dw = np.where(moving, two_pi * np.sin(two_pi * u) / move, 0.0)
        return s, w, dw

    # -- samples ---------------------------------------------------------------------------------

    def sample(self, t) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Per hand ``(q, dq, ddq)`` at times ``t`` [s]: arrays of shape ``t.shape + (7,)``."""
        s, w, dw = self.warp(t)
        s = s[..., None, None]
        w = w[..., None]
        dw = dw[..., None]
        out = {}
        for h in HANDS:
            arg = self.omega[h] * s + self.phase[h]  # (..., 7, K)
            a = self.amp[h]
            qs = self.centre[h] + np.sum(a * np.sin(arg), axis=-1)
            d1 = np.sum(a * self.omega[h] * np.cos(arg), axis=-1)  # dq/ds
            d2 = -np.sum(a * self.omega[h] ** 2 * np.sin(arg), axis=-1)  # d²q/ds²
            out[h] = (qs, w * d1, dw * d1 + w * w * d2)
        return out

    def start(self) -> dict[str, np.ndarray]:
        """Per hand the (7,) pose at t = 0 (where the robot must be, at rest, when the excitation starts)."""
        return {h: v[0] for h, v in self.sample(0.0).items()}

    def bounds(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Per hand the (lower, upper) (7,) box the trajectory stays in [rad]."""
        return {h: (self.centre[h] - self.half_range[h], self.centre[h] + self.half_range[h]) for h in HANDS}

    def peak_speed(self) -> dict[str, np.ndarray]:
        """Per hand the (7,) bound on |q̇| [rad/s] (2 Σ_k |A_jk| ω_jk)."""
        return {h: 2.0 * np.sum(np.abs(self.amp[h]) * self.omega[h], axis=-1) for h in HANDS}

    def check_limits(self, q_lower: dict[str, np.ndarray], q_upper: dict[str, np.ndarray], margin_rad: float = 0.15) -> None:
        """Raise :class:`ExcitationError` if a joint's box comes within ``margin_rad`` of its limits.

        ``q_lower`` / ``q_upper``: per hand (7,) joint limits [rad] (e.g. from
        ``RobotModel.q_lower_motor[rm.arm_motor_idx[hand]]``).
        """
        for h, (lo, hi) in self.bounds().items():
            ql = np.asarray(q_lower[h], dtype=float)
            qu = np.asarray(q_upper[h], dtype=float)
            bad = np.flatnonzero((lo < ql + margin_rad) | (hi > qu - margin_rad))
            if bad.size:
                j = int(bad[0])
                raise ExcitationError(
                    f"{h} arm joint {j}: excitation box [{lo[j]:.3f}, {hi[j]:.3f}] rad is not "
                    f"{margin_rad} rad inside the limits [{ql[j]:.3f}, {qu[j]:.3f}]"
                )
