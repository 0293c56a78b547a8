"""The 100 Hz contract-driven adaptation step (paper eq. adaptation, eq. contract-objective, Supp. S1).

Usage::

    ad = AdaptationStep(imp_params, AdaptationParams())
    ad.start(specs)                       # a new contract: parameters reset to their start values
    out = ad.step(resolved, motion)       # every 10 ms; out.theta[hand] goes to the impedance loop

``resolved`` are the contract's specs with this cycle's bases (kpid.kernel.directions), in the
same order as given to :meth:`start`; ``motion[hand]`` is the hand's HandMotionState for every
hand that has specs. The step is deterministic; the injected ``clock_ns`` is read only to
measure the solve and step times reported in the output.

Non-finite or inconsistent inputs (wrong spec list, bad basis, missing hand, a non-finite or
misshapen motion vector) never change the parameters: the step keeps them, renders θ with the
new bases if those are valid (else repeats the last θ), and flags ``input_invalid``.
"""

from __future__ import annotations

import math
import time
from typing import Callable

import numpy as np

from kpid.errors import SolverError, ValidationError
from kpid.kernel.types import CHANNELS, HANDS, REQUIREMENTS, SPACES, HandMotionState, ResolvedSpec, SpecDef, Theta

from .closed_form import gain_update
from .layout import Layout
from .output import AdaptationOutput, SpecAdaptation
from .params import AdaptationParams, check_solver
from .prediction import F_E, F_V, F_W, fill_predictions
from .qp import build_qp, solve
from .render import Renderer, geometry
from .state import ContractParameters

__all__ = ["AdaptationStep"]

_MOTION_FIELDS = ("e_cond", "e_nom_h", "e_cond_h", "dr_drho_h", "twist", "wrench_est")


class AdaptationStep:
    """Contract-driven adaptation of θ = (K, D, ρ, F_ff) for both palms in one problem."""

    def __init__(self, imp_params, params: AdaptationParams | None = None, clock_ns: Callable[[], int] | None = None):
        self.imp = imp_params
        self.params = params if params is not None else AdaptationParams()
        if self.params.enabled:
            check_solver(self.params.solver)  # the config check may have found only the solver's package
        self._clock = clock_ns if clock_ns is not None else time.perf_counter_ns
        self._renderer = Renderer(imp_params)
        self._defaults = self._renderer.defaults()
        self.start([])

    # ------------------------------------------------------------------ contract
    def start(self, specs: list[SpecDef]) -> None:
        """Begin a contract: k_i = the spec's stiffness or its space's default, u_i = 0 (a constrained
        feedforward spec along one direction: its band's target, see :mod:`.state`), ρ = 1 for both hands.

        Raises :class:`kpid.errors.ValidationError` for a spec with an unknown hand, space,
        requirement or channel, no channel, or inverted bounds.
        """
        issues = []
        for i, s in enumerate(specs):
            if s.hand not in HANDS:
                issues.append((f"specs[{i}].hand", f"must be one of {HANDS}, got {s.hand!r}"))
            if s.space not in SPACES:
                issues.append((f"specs[{i}].space", f"must be one of {SPACES}, got {s.space!r}"))
            if s.requirement not in REQUIREMENTS:
                issues.append((f"specs[{i}].requirement", f"must be one of {REQUIREMENTS}, got {s.requirement!r}"))
            if not s.channels or not set(s.channels) <= set(CHANNELS):
                issues.append((f"specs[{i}].channels", f"must be a non-empty subset of {CHANNELS}, got {sorted(s.channels)!r}"))
            for nm in ("f_min", "f_max"):
                v = getattr(s, nm)
                if v is not None and not math.isfinite(v):
                    issues.append((f"specs[{i}].{nm}", f"must be finite or None, got {v!r}"))
            if s.f_min is not None and s.f_max is not None and s.f_min > s.f_max:
                issues.append((f"specs[{i}]", f"f_min must not exceed f_max, got [{s.f_min}, {s.f_max}]"))
        if issues:
            raise ValidationError(issues)
        self._specs = list(specs)
        self._state = ContractParameters(self._specs, self.imp, self.params)
        self._layout: Layout | None = None
        self._last_theta = {h: t.copy() for h, t in self._defaults.items()}

    @property
    def specs(self) -> list[SpecDef]:
        return list(self._specs)

    def stiffness(self, i: int) -> float:
        """Current contract-frame stiffness k_i of spec i [N/m | N·m/rad]."""
        return float(self._state.k[i])

    def feedforward(self, i: int) -> np.ndarray:
        """Current feedforward magnitudes u_i of spec i along its basis [N | N·m] (empty before the first step)."""
        u = self._state.u
        return np.zeros(0) if u is None else u[self._layout.cols[i]].copy()

    def rho(self, hand: str) -> float:
        return float(self._state.rho[hand])

    # ------------------------------------------------------------------ checks
    def _check_specs(self, resolved) -> tuple[str, list[np.ndarray]]:
        """Spec list and basis shapes (finiteness and orthonormality are checked in geometry())."""
        specs = self._specs
        if len(resolved) != len(specs):
            return f"expected {len(specs)} resolved specs, got {len(resolved)}", []
        bases = []
        layout = self._layout
        for i, (rs, sd) in enumerate(zip(resolved, specs)):
            s = rs.spec
            if s is not sd and (s.index != sd.index or s.hand != sd.hand or s.space != sd.space):
                return f"resolved[{i}] is spec {s.index} ({s.hand}, {s.space}), expected {sd.index} ({sd.hand}, {sd.space})", []
            B = rs.basis
            if type(B) is not np.ndarray or B.dtype != np.float64:
                try:
                    B = np.asarray(B, dtype=float)
                except (TypeError, ValueError):
                    return f"resolved[{i}].basis is not numeric", []
            shp = B.shape
            if len(shp) != 2 or shp[0] != 3 or not 1 <= shp[1] <= 2:
                return f"resolved[{i}].basis must be (3, 1) or (3, 2), got {shp}", []
            if layout is not None and shp[1] != layout.dims[i]:
                return f"resolved[{i}].basis has {shp[1]} columns, the contract started with {layout.dims[i]}", []
            bases.append(B)
        return "", bases

    def _check_motion(self, motion, layout) -> str:
        """Copy each hand's motion vectors into layout.MBt (rows prediction.F_*, columns the hand's
        6 of 12); a reason if any is missing, misshapen or non-finite."""
        MBt = layout.MBt
        for hand in layout.hands:
            ms = motion.get(hand) if isinstance(motion, dict) else None
            if ms is None:
                return f"motion[{hand!r}] is missing"
            o = layout.hoff[hand]
            blk = MBt[:, o : o + 6]
            for r, name in enumerate(_MOTION_FIELDS):
                v = getattr(ms, name, None)
                if not (type(v) is np.ndarray and v.shape == (6,)) and np.shape(v) != (6,):
                    return f"motion[{hand!r}].{name} must have shape (6,), got {np.shape(v) if v is not None else None}"
                try:
                    blk[r] = v
                except (TypeError, ValueError):
                    return f"motion[{hand!r}].{name} is not numeric"
            if not np.isfinite(blk).all():
                bad = [n for r, n in enumerate(_MOTION_FIELDS) if not np.isfinite(blk[r]).all()]
                return f"motion[{hand!r}]: non-finite {', '.join(bad)}"
        return ""

    def _ensure_layout(self, bases) -> Layout:
        if self._layout is None:
            dims = [B.shape[1] for B in bases]
            self._layout = Layout(self._specs, dims, self.params, self.imp)
            self._state.allocate(self._layout)
        return self._layout

    def render(self, resolved: list[ResolvedSpec]) -> dict[str, Theta]:
        """θ per hand of the *current* parameters with these bases (no update). Raises ValueError if invalid."""
        if not self._specs:
            if resolved:
                raise ValueError(f"resolved: expected 0 resolved specs, got {len(resolved)}")
            return _copy(self._defaults)
        reason, bases = self._check_specs(resolved)
        if not reason:
            layout = self._ensure_layout(bases)
            reason, geo = geometry(layout, bases)
        if reason:
            raise ValueError(f"resolved: {reason}")
        return self._renderer.render(self._state, layout, geo)

    # ------------------------------------------------------------------ step
    def step(self, resolved: list[ResolvedSpec], motion: dict[str, HandMotionState]) -> AdaptationOutput:
        """One adaptation cycle: θ_{t+1} from θ_t and s_t (see module docstring)."""
        t0 = self._clock()
        p = self.params
        if not self._specs:
            reason = "" if len(resolved) == 0 else f"expected 0 resolved specs, got {len(resolved)}"
            status = "input_invalid" if reason else "no_contract"
            return self._output(_copy(self._defaults), [], status, False, 0.0, t0, invalid=reason)

        reason, bases = self._check_specs(resolved)
        if not reason:
            layout = self._ensure_layout(bases)
            reason, geo = geometry(layout, bases)
        if reason:
            return self._output(_copy(self._last_theta), self._nan_reports(), "input_invalid", False, 0.0, t0, invalid=reason)
        state = self._state
        b_spec, beta_spec = self._renderer.spec_damping(state, layout)

        reason = self._check_motion(motion, layout)
        if reason:
            thetas = self._renderer.render(state, layout, geo, b_spec)
            self._last_theta = thetas
            return self._output(_copy(thetas), self._nan_reports(), "input_invalid", False, 0.0, t0, invalid=reason)

        fill_predictions(layout, state, geo, b_spec, beta_spec)
        y0 = layout.proj[:, F_W]  # measured force along every column

        if not p.enabled:
            thetas = self._renderer.render(state, layout, geo, b_spec)
            self._last_theta = thetas
            return self._output(_copy(thetas), self._reports(layout, y0, y0, None), "disabled", False, 0.0, t0)

        dtheta = layout.dtheta
        dtheta.fill(0.0)
        unatt = None
        err = ""
        if layout.closed_form:
            ts = self._clock()
            status = "closed_form"
            s = self._specs[0]
            j = layout.k_var[0]
            a = float(layout.M[0, j])
            k = float(state.k[0])
            f_hat = float(y0[0])
            dk = float(layout.kv_dk[0])
            lo, hi = max(state.k_lo[0], k - dk), min(state.k_hi[0], k + dk)
            k_new = gain_update(k, f_hat, s.f_min, s.f_max, a, lo, hi, p.gain_authority_min)
            dtheta[j] = k_new - k
            f_pred = f_hat + a * dtheta[j]
            unatt = [(s.f_max is not None and f_pred > s.f_max + p.slack_tol) or (s.f_min is not None and f_pred < s.f_min - p.slack_tol)]
            solve_us = (self._clock() - ts) / 1000.0
        else:
            cdir = {i: self._norm_direction(layout, i, state, geo) for i, _, _ in layout.poly}
            build_qp(layout, state, p, cdir)
            ts = self._clock()
            try:
                z = solve(layout, p.solver)
                status = "optimal"
            except SolverError as exc:
                z = None
                status = "solver_failed"
                err = str(exc)
            solve_us = (self._clock() - ts) / 1000.0
            if z is not None:
                nt = layout.n_theta
                sc = layout.scale
                np.clip(z[:nt] * sc, layout.lb[:nt] * sc, layout.ub[:nt] * sc, out=dtheta)
                tol = p.slack_tol
                unatt = [js >= 0 and z[js] > tol for js in layout.slack]

        untrusted = [h for h in HANDS if h in motion and not motion[h].wrench_trusted]
        if untrusted:
            self._freeze(layout, dtheta, untrusted)
        self._apply(layout, dtheta)
        thetas = self._renderer.render(state, layout, geo)
        self._last_theta = thetas
        y_pred = y0 + layout.M @ dtheta
        reports = self._reports(layout, y0, y_pred, unatt)
        self._explain(reports, motion)
        return self._output(_copy(thetas), reports, status, layout.closed_form, solve_us, t0, error=err)

    # ------------------------------------------------------------------ helpers
    def _freeze(self, layout: Layout, dtheta: np.ndarray, hands: list[str]) -> None:
        """Hold the parameters of ``hands`` (their gains, feedforward and ρ) this step: their wrench
        estimate cannot be trusted, so nothing may follow it."""
        for i, s in enumerate(self._specs):
            if s.hand not in hands:
                continue
            if layout.k_var[i] >= 0:
                dtheta[layout.k_var[i]] = 0.0
            if layout.u_var[i] >= 0:
                dtheta[layout.u_var[i]:layout.u_var[i] + layout.dims[i]] = 0.0
        for h in hands:
            j = layout.rho_var.get(h, -1)
            if j >= 0:
                dtheta[j] = 0.0

    @staticmethod
    def _explain(reports: list[SpecAdaptation], motion: dict[str, HandMotionState]) -> None:
        """Say why a band is out of reach: the hand's wrench estimate is not trusted (the spec was
        held), or a joint of the arm is at its limit while the band is missed (unattainable)."""
        for r in reports:
            m = motion.get(r.hand)
            if m is None:
                continue
            if not m.wrench_trusted:
                r.reason = f"wrench estimate not trusted (confidence {m.wrench_confidence:.2f})"
            elif m.limit_joints and not r.band_held and (r.f_min is not None or r.f_max is not None):
                r.unattainable = True
                r.reason = "joint limit: " + ", ".join(m.limit_joints)

    def _apply(self, layout: Layout, dtheta: np.ndarray) -> None:
        st = self._state
        if layout.nk:
            st.k[layout.kv_spec] += dtheta[layout.kslice]
        if layout.ucol.size:
            st.u[layout.ucol] += dtheta[layout.uslice]
        for hand, j in layout.rho_var.items():
            if j >= 0:
                st.rho[hand] += float(dtheta[j])
        st.clip_()

    def _norm_direction(self, layout, i, state, geo):
        """Unit direction in a 2-D subspace for the f_min row and the polygon: the measured force,
        else the commanded wrench K e − D v + F_ff, else the first basis column."""
        c = layout.col0[i]
        y = layout.proj[c : c + 2, F_W]
        nrm = math.hypot(y[0], y[1])
        if nrm > 1e-9:
            return (float(y[0]) / nrm, float(y[1]) / nrm)
        s = layout.specs[i]
        th = self._renderer.render(state, layout, geo)[s.hand]
        o = layout.hoff[s.hand]
        w = th.stiffness @ layout.MBt[F_E, o : o + 6] - th.damping @ layout.MBt[F_V, o : o + 6] + th.feedforward
        return _unit2(geo.Lb[o : o + 6, c : c + 2].T @ w)

    def _reports(self, layout, y0, y_pred, unatt) -> list[SpecAdaptation]:
        p, st = self.params, self._state
        y0, y_pred, u = y0.copy(), y_pred.copy(), st.u.copy()  # the reports hold views of these
        y0l, ypl, k = y0.tolist(), y_pred.tolist(), st.k.tolist()
        out = []
        for i, s in enumerate(self._specs):
            c = layout.col0[i]
            cs = layout.cols[i]
            if layout.dims[i] == 1:
                fm, fp = y0l[c], ypl[c]
            else:
                fm, fp = math.hypot(y0l[c], y0l[c + 1]), math.hypot(ypl[c], ypl[c + 1])
            tol = p.band_tol_n if s.space == "translational" else p.band_tol_nm
            held = (s.f_min is None or fm >= s.f_min - tol) and (s.f_max is None or fm <= s.f_max + tol)
            out.append(
                SpecAdaptation(
                    s.index, s.name, s.hand, s.space, s.requirement, s.f_min, s.f_max, fm, fp, y0[cs], y_pred[cs],
                    held, bool(unatt[i]) if unatt is not None else False, k[i], u[cs],
                )
            )
        return out

    def _nan_reports(self) -> list[SpecAdaptation]:
        st, layout = self._state, self._layout
        out = []
        for i, s in enumerate(self._specs):
            n = layout.dims[i] if layout is not None else 1
            u = st.u[layout.cols[i]].copy() if layout is not None and st.u is not None else np.zeros(n)
            nan = np.full(n, np.nan)
            out.append(
                SpecAdaptation(
                    s.index, s.name, s.hand, s.space, s.requirement, s.f_min, s.f_max, math.nan, math.nan,
                    nan, nan.copy(), False, False, float(st.k[i]), u,
                )
            )
        return out

    def _output(self, thetas, reports, status, closed, solve_us, t0, invalid: str = "", error: str = "") -> AdaptationOutput:
        rho = {h: float(self._state.rho[h]) for h in HANDS}
        solver = "" if status in ("closed_form", "no_contract", "disabled", "input_invalid") else self.params.solver
        return AdaptationOutput(
            theta=thetas,
            specs=reports,
            rho=rho,
            solver=solver,
            status=status,
            used_closed_form=closed,
            solve_time_us=float(solve_us),
            step_time_us=(self._clock() - t0) / 1000.0,
            iterations=None,
            input_invalid=bool(invalid),
            invalid_reason=invalid,
            solver_error=error,
        )


def _copy(thetas: dict[str, Theta]) -> dict[str, Theta]:
    return {h: t.copy() for h, t in thetas.items()}


def _unit2(v) -> tuple[float, float]:
    n = math.hypot(float(v[0]), float(v[1]))
    return (float(v[0]) / n, float(v[1]) / n) if n > 1e-9 else (1.0, 0.0)
