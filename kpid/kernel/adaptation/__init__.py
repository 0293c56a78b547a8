"""Contract-driven adaptation of θ = (K, D, ρ, F_ff) at 100 Hz (paper eq. adaptation, Supp. S1).

- :mod:`.params` — :class:`AdaptationParams` (config table ``[adaptation]``);
- :mod:`.state` — contract-frame parameters (k_i, u_i per spec, ρ per hand);
- :mod:`.render` — this cycle's lifted bases (orthogonalised on overlap) and θ per hand from them;
- :mod:`.prediction` — force prediction (eq. S1) and tracking surrogate (eqs. S2–S3);
- :mod:`.closed_form` — eq. (gain) for one constrained gain-only direction;
- :mod:`.layout`, :mod:`.qp` — the bounded QP over the selected channels;
- :mod:`.step` — :class:`AdaptationStep`, the step object; :mod:`.output` its output;
- :mod:`.bench` — ``python -m kpid.kernel.adaptation.bench``: step timing (a tool, not kernel).
"""

from .params import AdaptationParams

__all__ = ["AdaptationParams", "AdaptationStep", "AdaptationOutput", "SpecAdaptation", "STATUSES"]

#: names imported on first use: the step needs qpsolvers (and so SciPy), which reading a
#: configuration (``AdaptationParams``) must not load
_LAZY = {"AdaptationStep": ".step", "AdaptationOutput": ".output", "SpecAdaptation": ".output", "STATUSES": ".output"}


def __getattr__(name: str):
    mod = _LAZY.get(name)
    if mod is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(mod, __name__), name)
    globals()[name] = value
    return value
