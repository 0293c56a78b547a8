"""Reference (phase) step: one hand's conditioned and nominal reference from a motion core.

Pure and deterministic: time is passed in as float seconds (e.g. ``t_ns * 1e-9``); no clock
reads, no I/O. World frame (the kernel's), SI units, 6-vectors ``[lin, ang]``.

Two phases are tracked, both in nominal seconds (see :mod:`kpid.kernel.motion.base`):

- the *nominal* phase s_nom = t − t_start, clipped to ``s_end``: where the nominal motion
  x*(s_nom) is, regardless of ρ and of the hand;
- the *conditioned* phase s, advanced every step by ρ · g · dt with ρ clipped to
  [rho_min, 1] and g the *lead gate* in [0, 1]: the conditioned reference r = x*(s) may not
  lead the hand by more than ``lead_max_m``. With ``lead`` the distance between the current
  conditioned reference position and the palm (``lead_measure="distance"``) or its component
  along the path tangent at the hand (``"along_tangent"``: sideways offsets, e.g. a reference
  pressed into a surface, then do not stall the motion), g = 1 for lead ≤ (1 − f)·lead_max and falls
  smoothly to 0 at lead_max, f = ``lead_soft_fraction``: with x = (lead_max − lead)/(f·lead_max),
  g = x (2 − x) (slope 0 where it leaves 1, so the advance rate has no kink there; finite slope
  at 0, so a held hand's lead settles on lead_max exponentially rather than creeping). The
  phase stops at lead_max, so the lead never exceeds lead_max by more than one step's advance.

The *direction phase* s_dir (``MotionCore.direction_phase``) is the path point nearest the
palm, at or behind s: the tangent the lead is measured along, and the tangent and normal hint
the trajectory directions of a contract resolve to (:meth:`ReferenceGenerator.tangent`), are
taken there, at the hand, not at the reference ahead of it.

Stream cores (:class:`~kpid.kernel.motion.stream.StreamCore`) are wall-clock driven: both
phases are t − core.t0, ρ and the lead gate do not apply, and ``stale`` is reported.

A core replaced at a cycle boundary (:meth:`ReferenceGenerator.replace`) starts from the
current conditioned reference: any offset between it and the new core's start pose is
blended out over ``ramp_s`` with a minimum-jerk weight (in time), so the target does not
jump. (The velocity can still change at the switch if the old core was moving.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from kpid.kernel.motion.base import MotionCore, MotionCoreError, MotionSample, min_jerk
from kpid.kernel.so3 import exp_so3, rotation_error
from kpid.kernel.types import HandMotionState, PalmTarget
from kpid.kernel.motion_params import MotionParams  # noqa: F401 - defined apart (no numpy for kpid.config), re-exported

__all__ = ["MotionParams", "ReferenceOutput", "ReferenceGenerator", "pose_minus"]

_ZERO6 = np.zeros(6)
_ZERO6.flags.writeable = False


@dataclass(slots=True)
class ReferenceOutput:
    """One reference step's result for one hand (world frame).

    ``target`` is the conditioned reference the impedance law tracks (twist = x*'(s)·ṡ plus
    any replace blend); ``nominal_pos``/``nominal_rot`` the nominal reference x*(s_nom).
    ``rate`` is the phase rate ṡ used this step (ρ·gate, 0 once done), ``lead_m`` the lead
    measured before the step [m], ``gate`` the lead gate in [0, 1]. ``progress`` = s / s_end
    (0 for endless cores, 1 for zero-length ones); ``done`` = s ≥ s_end.
    """

    target: PalmTarget
    nominal_pos: np.ndarray
    nominal_rot: np.ndarray
    s: float
    s_nom: float
    s_end: float
    progress: float
    done: bool
    rate: float
    lead_m: float
    gate: float
    stale: bool = False


def pose_minus(pos_a, rot_a, pos_b, rot_b) -> np.ndarray:
    """a ⊖ b = [p_a − p_b, log(R_a R_bᵀ)] (6,), world frame [m, rad]."""
    out = np.empty(6)
    out[0] = pos_a[0] - pos_b[0]
    out[1] = pos_a[1] - pos_b[1]
    out[2] = pos_a[2] - pos_b[2]
    rotation_error(rot_a, rot_b, out[3:])
    return out


class _Blend:
    """Offset (off_p, off_w) blended out over ``T`` seconds from ``t0`` (min-jerk weight)."""

    __slots__ = ("t0", "T", "off_p", "off_w")

    def __init__(self, t0: float, T: float, off_p: np.ndarray, off_w: np.ndarray):
        self.t0, self.T, self.off_p, self.off_w = t0, T, off_p, off_w

    def weight(self, t: float) -> tuple[float, float]:
        """(w, dw/dt): w goes 1 -> 0."""
        sig, dsig = min_jerk((t - self.t0) / self.T)
        return 1.0 - sig, -dsig / self.T

    def apply(self, t, pos, rot, vel=None, om=None):
        """Offset pose (and twist parts, if given) at time t."""
        w, dw = self.weight(t)
        pos = pos + w * self.off_p
        E = exp_so3(w * self.off_w)
        rot = E @ rot
        if vel is not None:
            vel = vel + dw * self.off_p
            om = E @ om + dw * self.off_w
        return pos, rot, vel, om


class ReferenceGenerator:
    """Conditioned/nominal reference of one hand (see the module docstring).

    Usage: ``start(core, t)`` once, then ``step(t, rho, palm_pos)`` every control tick
    (500 Hz), ``hand_motion_state(...)`` every adaptation cycle, ``replace(core, t)`` for a new
    motion. Times are kernel times in float seconds.
    """

    def __init__(self, params: MotionParams | None = None):
        self.params = params if params is not None else MotionParams()
        self._core: MotionCore | None = None
        self._t_start = 0.0
        self._t_last = 0.0
        self._s = 0.0
        self._s_nom = 0.0
        self._s_dir = 0.0
        self._blend: _Blend | None = None
        self._cond_pos: np.ndarray | None = None
        self._cond_rot: np.ndarray | None = None
        self._out: ReferenceOutput | None = None

    # -- state ---------------------------------------------------------------------
    @property
    def core(self) -> MotionCore | None:
        return self._core

    @property
    def started(self) -> bool:
        return self._core is not None

    @property
    def s(self) -> float:
        """Conditioned phase [nominal s]."""
        return self._s

    @property
    def s_nom(self) -> float:
        """Nominal phase [nominal s]."""
        return self._s_nom

    @property
    def output(self) -> ReferenceOutput | None:
        """The last step's output (None before the first step)."""
        return self._out

    def pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Current conditioned reference (pos (3,), rot (3,3)); build a new core from here."""
        self._need_core()
        return self._cond_pos.copy(), self._cond_rot.copy()

    @property
    def s_dir(self) -> float:
        """Direction phase [nominal s]: where the last step evaluated the path's directions and the
        lead, the path point nearest the hand (``MotionCore.direction_phase``)."""
        return self._s_dir

    def tangent(self) -> np.ndarray | None:
        """Unit tangent (3,) of the nominal path at the hand (the direction phase), or None."""
        self._need_core()
        t = self._core.tangent(self._s_dir)
        return None if t is None else np.array(t)

    def normal_hint(self) -> np.ndarray | None:
        """The core's preferred normal direction (3,) at the hand (the direction phase), or None."""
        self._need_core()
        n = self._core.normal_hint(self._s_dir)
        return None if n is None else np.array(n)

    def _need_core(self) -> None:
        if self._core is None:
            raise MotionCoreError("reference generator: no motion core started", None)

    # -- transitions -----------------------------------------------------------------
    def start(self, core: MotionCore, t: float) -> None:
        """Start ``core`` at kernel time ``t`` [s] (phase 0; no blending)."""
        if not isinstance(core, MotionCore):
            raise MotionCoreError("core: must be a MotionCore", core)
        t = float(t)
        if core.is_stream:
            p = self.params
            core.configure(p.stream_max_step_m, p.stream_max_speed_m_s, p.stream_max_rate_rad_s, p.stream_future_s)
        self._core = core
        self._t_start = t
        self._t_last = t
        self._blend = None
        s0 = max(t - core.t0, 0.0) if core.is_stream else 0.0
        self._s = self._s_nom = self._s_dir = s0
        smp = core.sample(s0)
        self._cond_pos, self._cond_rot = smp.pos, smp.rot
        self._out = None

    def replace(self, core: MotionCore, t: float) -> None:
        """Switch to ``core`` at time ``t`` without a jump of the conditioned target.

        The offset from the new core's start pose to the current conditioned reference is
        blended out over ``params.ramp_s``. Without a running core this is :meth:`start`.
        """
        if self._core is None:
            self.start(core, t)
            return
        cur_pos, cur_rot = self._cond_pos, self._cond_rot
        self.start(core, t)
        off_p = np.asarray(cur_pos, dtype=float) - self._cond_pos
        off_w = rotation_error(cur_rot, self._cond_rot)
        if float(off_p @ off_p) + float(off_w @ off_w) > 1e-18:
            self._blend = _Blend(float(t), self.params.ramp_s, off_p, off_w)
            self._cond_pos, self._cond_rot, _, _ = self._blend.apply(t, self._cond_pos, self._cond_rot)

    # -- the 500 Hz step -----------------------------------------------------------------
    def _lead(self, palm_pos) -> float:
        c = self._cond_pos
        dx = c[0] - palm_pos[0]
        dy = c[1] - palm_pos[1]
        dz = c[2] - palm_pos[2]
        if self.params.lead_measure == "distance":
            return math.sqrt(dx * dx + dy * dy + dz * dz)
        tg = self._core.tangent(self._s_dir)
        if tg is None:
            return 0.0
        return max(dx * tg[0] + dy * tg[1] + dz * tg[2], 0.0)

    def gate(self, lead: float) -> float:
        """Lead gate g(lead) in [0, 1] (1 = advance freely, 0 = stop)."""
        L = self.params.lead_max_m
        f = self.params.lead_soft_fraction
        if lead >= L:
            return 0.0
        if f == 0.0:
            return 1.0
        x = (L - lead) / (f * L)
        if x >= 1.0:
            return 1.0
        return x * (2.0 - x)

    def step(self, t: float, rho: float, palm_pos) -> ReferenceOutput:
        """Advance to kernel time ``t`` [s] with reference conditioning ``rho`` and the measured
        palm position ``palm_pos`` (3,) [m, world]. A time before the last step counts as dt = 0.
        """
        core = self._core
        if core is None:
            self._need_core()
        p = self.params
        dt = t - self._t_last
        if dt < 0.0:
            dt = 0.0
        self._t_last = t
        rho = p.rho_min if rho < p.rho_min else (1.0 if rho > 1.0 else float(rho))
        self._s_dir = core.direction_phase(palm_pos, self._s)
        lead = self._lead(palm_pos)
        s_end = core.s_end
        stale = False
        if core.is_stream:
            s = t - core.t0
            if s < 0.0:
                s = 0.0
            s_nom = s
            g = 1.0
            rate = 1.0
            stale = core.stale(t)
        else:
            g = self.gate(lead)
            s = self._s
            if s < s_end:
                rate = rho * g
                s += rate * dt
                if s >= s_end:
                    s = s_end
            else:
                rate = 0.0
            s_nom = t - self._t_start
            if s_nom > s_end:
                s_nom = s_end
        self._s = s
        self._s_nom = s_nom
        smp = core.sample(s)
        nom = smp if s_nom == s else core.sample(s_nom)
        pos, rot, npos, nrot = smp.pos, smp.rot, nom.pos, nom.rot
        twist = np.empty(6)
        if self._blend is not None:
            bl = self._blend
            if t - bl.t0 >= bl.T:
                self._blend = None
                twist[:3] = smp.dpos_ds * rate
                twist[3:] = smp.omega_ds * rate
            else:
                pos, rot, vel, om = bl.apply(t, pos, rot, smp.dpos_ds * rate, smp.omega_ds * rate)
                twist[:3] = vel
                twist[3:] = om
                npos, nrot, _, _ = bl.apply(t, npos, nrot)
        else:
            twist[:3] = smp.dpos_ds * rate
            twist[3:] = smp.omega_ds * rate
        self._cond_pos, self._cond_rot = pos, rot
        if s_end == math.inf:
            progress = 0.0
        elif s_end <= 0.0:
            progress = 1.0
        else:
            progress = s / s_end
        out = ReferenceOutput(
            PalmTarget(pos, rot, twist), npos, nrot, s, s_nom, s_end, progress, s >= s_end,
            rate if s < s_end else 0.0, lead, g, stale,
        )
        self._out = out
        return out

    # -- the adaptation step's view -------------------------------------------------------
    def _sample_at(self, s: float, t: float) -> tuple[np.ndarray, np.ndarray, MotionSample]:
        smp = self._core.sample(s)
        if self._blend is None or t - self._blend.t0 >= self._blend.T:
            return smp.pos, smp.rot, smp
        pos, rot, _, _ = self._blend.apply(t, smp.pos, smp.rot)
        return pos, rot, smp

    def hand_motion_state(
        self, palm_pos, palm_rot, twist, wrench_est, rho: float, h: float = 0.01
    ) -> HandMotionState:
        """Motion quantities at the last step's time t for the adaptation step (world frame).

        e_cond = r_t ⊖ x; e_nom_h = x*(min(s_nom + h, s + ρh + nominal_lead_max_s)) ⊖ x;
        e_cond_h = r(s + ρh) ⊖ x;
        dr_drho_h = ∂r(s + ρh)/∂ρ = [dpos_ds · h, omega_ds · h] at s + ρh (0 once that reaches
        s_end); tangent = core.tangent(s_dir) (at the hand). Phases are clipped to s_end, ρ to [rho_min, 1]; an
        active replace blend is evaluated at t + h. For a stream both predictions are the
        stream at t + h and dr_drho_h = 0 (ρ does not act on a stream).
        ⊖ is [p_a − p_b, log(R_a R_bᵀ)].
        """
        self._need_core()
        core = self._core
        p = self.params
        rho = min(max(float(rho), p.rho_min), 1.0)
        t_h = self._t_last + h
        e_cond = pose_minus(self._cond_pos, self._cond_rot, palm_pos, palm_rot)
        dr = np.zeros(6)
        if core.is_stream:
            s_h = max(t_h - core.t0, 0.0)
            pos, rot, _ = self._sample_at(s_h, t_h)
            e_nom_h = pose_minus(pos, rot, palm_pos, palm_rot)
            e_cond_h = e_nom_h.copy()
        else:
            s_end = core.s_end
            # the nominal reference the objective sees leads the conditioned phase by at most
            # nominal_lead_max_s: on a closed path (a crank) an unbounded nominal phase laps the
            # hand and its Cartesian error points backwards
            s_n = min(self._s_nom + h, self._s + rho * h + p.nominal_lead_max_s, s_end)
            pos, rot, _ = self._sample_at(s_n, t_h)
            e_nom_h = pose_minus(pos, rot, palm_pos, palm_rot)
            s_raw = self._s + rho * h
            s_c = min(s_raw, s_end)
            pos, rot, smp = self._sample_at(s_c, t_h)
            e_cond_h = pose_minus(pos, rot, palm_pos, palm_rot)
            if s_raw < s_end:
                dr[:3] = smp.dpos_ds * h
                om = smp.omega_ds * h
                bl = self._blend
                if bl is not None and t_h - bl.t0 < bl.T:
                    om = exp_so3(bl.weight(t_h)[0] * bl.off_w) @ om
                dr[3:] = om
        tg = core.tangent(self._s_dir)
        return HandMotionState(
            e_cond=e_cond,
            e_nom_h=e_nom_h,
            e_cond_h=e_cond_h,
            dr_drho_h=dr,
            twist=np.array(twist, dtype=float).reshape(6),
            wrench_est=np.array(wrench_est, dtype=float).reshape(6),
            tangent=None if tg is None else np.array(tg),
        )
