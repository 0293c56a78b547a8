"""Parameters of the 100 Hz contract-driven adaptation step (paper eq. adaptation, Supp. S1).

Units: stiffness in N/m (translational) or N·m/rad (rotational), forces in N or N·m,
ρ dimensionless, feedforward in N or N·m, times in s. Each field's comment gives its unit.

Scaling. The optimisation runs in scaled increments ``z = Δθ / scale`` so that the
regulariser ``λ‖Δθ‖²_R`` with ``R = diag(1/scale²)`` becomes ``λ‖z‖²`` (paper: "a
positive-definite R accounting for their different units"). The compliant preference is
normalised by the same stiffness scale, ``w_compliant · n · ((k − k_soft)/k_scale)²`` (n = 1
for a direction, 2 for a subspace: the squared Frobenius norm of the restricted stiffness
error), so ``w_compliant`` is dimensionless and comparable with ``lam``. The tracking
weights ``q_nominal``/``q_conditioned`` are per m² (translational) or per rad² (rotational).
"""

from __future__ import annotations

from typing import Annotated

import msgspec

from kpid.params import NonNegative, Params, Positive

__all__ = ["AdaptationParams"]


class AdaptationParams(Params):
    """Weights, bounds and trust region of the adaptation step (config table ``[adaptation]``)."""

    solver: str = "daqp"  # any solver in qpsolvers.available_solvers (checked in __post_init__: depends on the machine)
    enabled: bool = True  # False = KPI-fixed: θ held at the contract's start values
    use_closed_form: bool = True  # eq. (gain) for a single constrained gain-only direction
    horizon_s: Annotated[float, msgspec.Meta(gt=0, le=1)] = 0.01  # h of the tracking surrogate (eq. S2) [s]; one adaptation period (<= 1 s: a short horizon)
    lam: Positive = 1.0  # λ of the regulariser (dimensionless, acts on scaled increments)
    k_scale_trans_n_m: Positive = 100.0  # R_k = 1/k_scale² for translational stiffness [N/m]
    k_scale_rot_nm_rad: Positive = 3.0  # ... rotational stiffness [N·m/rad]
    rho_scale: Positive = 0.1  # R_ρ = 1/ρ_scale² [-]
    u_scale_n: Positive = 5.0  # R_u = 1/u_scale² for translational feedforward [N]
    u_scale_nm: Positive = 0.5  # ... rotational feedforward [N·m]
    q_nominal: NonNegative = 1e5  # weight of the predicted nominal tracking error [1/m² | 1/rad²]
    q_conditioned: NonNegative = 1e5  # weight of the predicted conditioned-reference error [1/m² | 1/rad²]
    w_compliant: NonNegative = 1.0  # compliant stiffness preference (dimensionless, see module doc)
    rho_min: Annotated[float, msgspec.Meta(ge=0, lt=1)] = 0.0  # ρ ∈ [rho_min, 1]
    # Prior of ρ toward the commander's nominal rate: + w_rho_nominal (ρ − 1)². The paper's
    # regulariser only anchors ρ to its last value; then ρ moves the conditioned error directly
    # but the nominal error only through the extra push (g k ≈ 0.08), so the tracking term alone
    # drives ρ to 0 for any lag and the reference stops with the hand (measured on the winch:
    # ρ = 0 within 0.5 s, crank stalled). With the prior ρ departs from 1 in proportion to the
    # conditioned lag: at 10, 1 − ρ ≈ 16 · lag[m] · speed[m/s] / 0.17, about 0.8 for a 5 cm lag at
    # the winch's 0.17 m/s. 0 gives the paper's objective exactly.
    w_rho_nominal: NonNegative = 10.0
    u_max_n: NonNegative = 30.0  # |u_c| ≤ u_max per feedforward component, translational [N]
    u_max_nm: NonNegative = 3.0  # ... rotational [N·m]
    # Band-consistent feedforward (a 1-D constrained spec with the feedforward channel): u stays
    # within [f_min − k e, f_max − k e] widened by this margin, the u that would put the
    # quasi-static contact force f = k e + u in the band (see .qp). 2 N is about the wrench
    # estimate's mean error on the winch and the box (2.1–2.4 N), the model error the
    # adaptation may need to absorb; a huge margin turns the bound off. Added after the first writing run
    # (seed 0) showed u winding up to u_max in free space.
    u_band_margin_n: NonNegative = 2.0  # [N]
    u_band_margin_nm: NonNegative = 0.2  # ... rotational [N·m]
    dk_max_per_step_trans_n_m: Positive = 200.0  # trust region |Δk| per step, translational [N/m]
    dk_max_per_step_rot_nm_rad: Positive = 8.0  # ... rotational [N·m/rad]
    drho_max_per_step: Positive = 0.05  # |Δρ| per step [-]
    du_max_per_step_n: Positive = 5.0  # |Δu_c| per step, translational [N]
    du_max_per_step_nm: Positive = 0.5  # ... rotational [N·m]
    slack_weight: Positive = 1e6  # band slack penalty slack_weight·(s + s²), s in N | N·m
    slack_tol: Positive = 1e-3  # slack above this flags the band unattainable [N | N·m]
    band_tol_n: NonNegative = 0.5  # tolerance of the reported band_held, translational [N]
    band_tol_nm: NonNegative = 0.05  # ... rotational [N·m]
    gain_authority_min: Positive = 1e-6  # |∂f/∂k| below this [m | rad]: gain has no authority, k kept
    norm_facets: Annotated[int, msgspec.Meta(ge=4, le=64)] = 8  # facets of the circumscribed polygon bounding a subspace force norm

    def __post_init__(self):
        super().__post_init__()
        # a rule on one field that no Meta constraint expresses: the solver must be installed here
        if _installed(self.solver):
            return  # its package is there: qpsolvers (and SciPy, ~0.3 s) need not be imported to say so
        check_solver(self.solver)


#: qpsolvers' names of common solvers -> the package each imports. A solver whose package is found
#: passes the configuration check without importing qpsolvers (reading a config stays fast, e.g.
#: for ``kpid status``); the adaptation step checks it against qpsolvers itself when it is built.
#: Any other name is checked against ``qpsolvers.available_solvers`` at once.
SOLVER_PACKAGES = {"daqp": "daqp", "osqp": "osqp", "quadprog": "quadprog", "proxqp": "proxsuite", "clarabel": "clarabel",
                   "cvxopt": "cvxopt", "ecos": "ecos", "highs": "highspy", "piqp": "piqp", "scs": "scs", "qpalm": "qpalm"}


def _installed(solver: str) -> bool:
    import importlib.util

    pkg = SOLVER_PACKAGES.get(solver)
    try:
        return pkg is not None and importlib.util.find_spec(pkg) is not None
    except (ImportError, ValueError):
        return False


def check_solver(solver: str) -> None:
    """Raise ValueError(``solver: ...``, naming the solvers available here) unless qpsolvers offers
    ``solver`` on this machine."""
    import qpsolvers

    available = list(qpsolvers.available_solvers)
    if solver not in available:
        raise ValueError(f"solver: unknown QP solver {solver!r}; available solvers here: {', '.join(available) or 'none'}")
