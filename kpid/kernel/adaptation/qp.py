"""The bounded QP of eq. (adaptation) over the selected channels, in scaled increments.

    minimise   ½ zᵀ P z + qᵀ z
    subject to G z ≤ h,  lb ≤ z ≤ ub

with z = [Δθ / scale, slacks]. The cost collects

- λ ‖Δθ/scale‖² (the regulariser λ‖θ − θ_t‖²_R, R = diag(1/scale²));
- Σ_tracking columns q_nominal ẽ_nom² + q_conditioned ẽ_cond² (eqs. S2–S3, :mod:`.prediction`);
- Σ_compliant w n ((k + Δk − k_soft)/k_scale)²;
- Σ_hands with the reference channel w_rho_nominal (ρ + Δρ − 1)² (a prior toward the nominal rate);
- Σ_bands slack_weight (s + s²): an exact (L1) penalty, zero slack whenever the band is
  attainable within the parameter bounds and trust region, the least-violation point
  otherwise; the quadratic part keeps P positive definite.

The box holds the parameter bounds intersected with the per-step trust region. The QP is
solved through :func:`qpsolvers.solve_problem` (its Solution carries found/not-found, which
``solve_qp`` hides); any failure is raised as :class:`kpid.errors.SolverError`.
"""

from __future__ import annotations

import numpy as np
import qpsolvers
from qpsolvers import Problem

from kpid.errors import SolverError

from .prediction import F_DR, F_E, F_ECOND, F_ENOM, F_V, F_W, surrogate_gains

__all__ = ["build_qp", "solve"]


def build_qp(layout, state, params, cdir) -> None:
    """Fill layout.P, q, G, h, lb, ub from layout.M, layout.proj, k_col, b_col and the state.

    ``cdir[i]`` is the unit direction (2,) in a 2-D subspace along which the f_min row is
    linearised and the f_max polygon oriented (only for the specs in ``layout.poly``).
    """
    nt = layout.n_theta
    P, q, G, hv, lb, ub = layout.P, layout.q, layout.G, layout.h, layout.lb, layout.ub
    scale = layout.scale
    proj = layout.proj
    Ms = layout.M * scale

    Ptt = layout.reg.copy()
    T = layout.n_track
    if T:
        # residuals ẽ = c + A z, weighted by sqrt(2q): ½zᵀ(AᵀA)z + (Aᵀc)ᵀz = q‖ẽ‖² + const
        tc = layout.tc
        A2, c2 = layout.A2, layout.c2
        g = surrogate_gains(layout.k_col[tc], layout.b_col[tc], params.horizon_s)
        gM = Ms[tc]
        gM *= g[:, None]
        np.multiply(gM, -layout.sqrt_wn, out=A2[:T])
        np.multiply(gM, -layout.sqrt_wc, out=A2[T:])
        pt = proj[tc]
        if layout.tc_rho_row.size:  # ẽ_cond also moves with the reference: + l_cᵀ ∂r/∂ρ Δρ
            A2[T:] += pt[:, F_DR, None] * layout.tc_rho_sel
        hvp = params.horizon_s * pt[:, F_V]
        np.multiply(pt[:, F_ENOM] - hvp, layout.sqrt_wn, out=c2[:T])
        np.multiply(pt[:, F_ECOND] - hvp, layout.sqrt_wc, out=c2[T:])
        Ptt += A2.T @ A2
        q[:nt] = A2.T @ c2
    else:
        q[:nt] = 0.0
    if layout.comp_var.size:  # (its curvature is in layout.reg)
        cs = layout.comp_spec
        q[layout.comp_var] += layout.comp_w2_scaled * (state.k[cs] - state.k_soft[cs])
    P[:nt, :nt] = Ptt
    if params.w_rho_nominal > 0.0:  # prior toward the nominal rate: w (ρ + Δρ − 1)²
        for hand, j in layout.rho_var.items():
            if j >= 0:
                sc = scale[j]
                P[j, j] += 2.0 * params.w_rho_nominal * sc * sc
                q[j] += 2.0 * params.w_rho_nominal * sc * (state.rho[hand] - 1.0)

    # box: parameter bounds ∩ trust region
    if layout.nk:
        ks = layout.kv_spec
        k = state.k[ks]
        lo = np.maximum(layout.kv_dk_neg, state.k_lo[ks] - k, out=lb[layout.kslice])
        hi = np.minimum(layout.kv_dk, state.k_hi[ks] - k, out=ub[layout.kslice])
        # no local force authority and no stiffness preference: keep k, as the closed form does
        # (else a band's slack could drive k to a bound through a vanishing gain)
        auth = layout.authority[layout.kslice]
        if auth.min() < params.gain_authority_min:
            dead = (auth < params.gain_authority_min) & ~layout.kv_keep_authority
            lo[dead] = 0.0
            hi[dead] = 0.0
    if layout.ucol.size:
        u = state.u[layout.ucol]
        np.maximum(layout.u_du_neg, layout.u_min - u, out=lb[layout.uslice])
        np.minimum(layout.u_du, layout.u_max - u, out=ub[layout.uslice])
        if layout.uband_pos.size:
            # band-consistent feedforward: in quasi-static contact the force along a constrained
            # direction is f = k e + u, so a u that puts f in [f_min, f_max] lies in
            # [f_min − k e, f_max − k e]; u is kept there (± the margin) and, when outside, moved
            # toward it within the trust region. Without it the linear prediction f̃ = f̂ + Δu,
            # which holds in contact, winds u up to u_max while the hand is in free space (a pen
            # approaching a board reached 30 N of feedforward and struck it at 44 N).
            bp, bc = layout.uband_pos, layout.uband_col
            spring = layout.k_col[bc] * proj[bc, F_E]
            lo_d = layout.uband_lo - spring - u[bp]
            hi_d = layout.uband_hi - spring - u[bp]
            lbu, ubu = lb[layout.uslice], ub[layout.uslice]
            tl, tu = lbu[bp], ubu[bp]
            lbu[bp] = np.maximum(tl, np.minimum(lo_d, tu))
            ubu[bp] = np.minimum(tu, np.maximum(hi_d, lbu[bp]))
    for hand, j in layout.rho_var.items():
        if j >= 0:
            r = state.rho[hand]
            dr = params.drho_max_per_step
            lb[j] = max(-dr, state.rho_min - r)
            ub[j] = min(dr, 1.0 - r)
    lb[:nt] /= scale
    ub[:nt] /= scale

    # band rows (slack columns, their cost and bounds are constant: set in Layout)
    y0 = proj[:, F_W]
    if layout.n_rows:  # 1-D rows (poly rows of 2-D specs are zero here and written below)
        G[:, :nt] = layout.band_sel @ Ms
        np.subtract(layout.band_h0, layout.band_sel @ y0, out=hv)
    rot = layout.rot2
    F = layout.facets
    for i, r, cnt in layout.poly:
        # 2-D force in the frame of the measured direction c: y' = [cᵀy, c⊥ᵀy], c⊥ = (−c1, c0)
        s = layout.specs[i]
        c = layout.col0[i]
        c0, c1 = cdir[i]
        rot[0, 0] = c0
        rot[0, 1] = c1
        rot[1, 0] = -c1
        rot[1, 1] = c0
        mp = rot @ Ms[c : c + 2]
        yp = rot @ y0[c : c + 2]
        if layout.has_max[i]:  # facet j: (cos a_j, sin a_j)ᵀ y' ≤ f_max, facet 0 along c
            nf = F.shape[0]
            G[r : r + nf, :nt] = F @ mp
            hv[r : r + nf] = s.f_max - F @ yp
            r += nf
        if layout.has_min[i]:  # cᵀ y ≥ f_min
            G[r, :nt] = -mp[0]
            hv[r] = yp[0] - s.f_min


class _DaqpBuffers:
    """The arrays of one layout's direct DAQP call, made once (the box first, as simple bounds)."""

    __slots__ = ("ms", "bupper", "blower", "sense", "A")

    def __init__(self, layout):
        ms, m = layout.lb.size, (layout.G.shape[0] if layout.n_rows else 0)
        self.ms = ms
        self.bupper = np.empty(ms + m)
        self.blower = np.full(ms + m, -1e30)
        self.sense = np.zeros(ms + m, dtype=np.intc)
        self.A = layout.G if m else np.zeros((0, layout.q.size))


def daqp_module():
    """The ``daqp`` extension module (imported on first use: other solvers do not need it)."""
    import daqp

    return daqp


def _solve_daqp(layout) -> np.ndarray:
    """DAQP called directly with the arrays qpsolvers would build (the box as simple bounds, then
    G z ≤ h): the same C solve, bit for bit, without qpsolvers' per-call Problem checks and copies
    (60 → 36 µs median on the 6-spec bench problem). No warm start: it did not pay on these 14-variable
    problems (40 µs) and would change the iterates."""
    buf = getattr(layout, "_daqp", None)  # a layout's arrays keep their sizes for its contract's life
    if buf is None:
        buf = layout._daqp = _DaqpBuffers(layout)
    ms = buf.ms
    buf.bupper[:ms] = layout.ub
    buf.blower[:ms] = layout.lb
    if layout.n_rows:
        buf.bupper[ms:] = layout.h
    buf.sense[:] = 0
    x, _obj, exitflag, _info = daqp_module().solve(layout.P, layout.q, buf.A, buf.bupper, buf.blower, buf.sense)
    if exitflag <= 0 or x is None:
        raise SolverError(f"daqp: no solution found (exit flag {exitflag})")
    return x


def solve(layout, solver: str) -> np.ndarray:
    """Solve the filled QP; returns z (nz,). Raises SolverError on any failure or non-finite result.
    ``daqp`` (the default) is called directly (:func:`_solve_daqp`); any other solver through qpsolvers."""
    if solver == "daqp":
        try:
            z = np.asarray(_solve_daqp(layout), dtype=float)
        except SolverError:
            raise
        except Exception as exc:  # noqa: BLE001 - solver errors of any kind
            raise SolverError(f"daqp: {type(exc).__name__}: {exc}") from exc
    else:
        z = _solve_qpsolvers(layout, solver)
    if z.shape != (layout.nz,) or not np.all(np.isfinite(z)):
        raise SolverError(f"{solver}: non-finite or misshapen solution")
    return z


def _solve_qpsolvers(layout, solver: str) -> np.ndarray:
    G = layout.G if layout.n_rows else None
    h = layout.h if layout.n_rows else None
    try:
        problem = Problem(layout.P, layout.q, G, h, None, None, layout.lb, layout.ub)
        sol = qpsolvers.solve_problem(problem, solver=solver)
    except Exception as exc:  # qpsolvers / solver errors of any kind
        raise SolverError(f"{solver}: {type(exc).__name__}: {exc}") from exc
    if not sol.found or sol.x is None:
        raise SolverError(f"{solver}: no solution found")
    return np.asarray(sol.x, dtype=float)
