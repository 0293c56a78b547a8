"""Parameters of the reference step (:class:`MotionParams`, the ``[motion]`` table).

Apart from :mod:`kpid.kernel.reference` (which re-exports it) so that reading a configuration
does not import numpy.
"""

from __future__ import annotations

from typing import Literal

from kpid.params import Fraction, Params, Positive

__all__ = ["MotionParams"]


class MotionParams(Params):
    """Parameters of the reference step (a TOML section of the kernel configuration).

    - ``lead_max_m`` [m] > 0: bound on how far the conditioned reference may lead the palm.
      Times the stiffness bound it is the most force the reference can call for along a
      tracking direction: the default 0.08 m at 1000 N/m is 80 N, about what a G1 arm can push
      at the palm (5 N·m wrist pitch over its 0.08 m lever is ~60 N, 25 N·m elbow over ~0.3 m
      is ~80 N). Measured on the winch (10 seeds): 0.05 m (50 N) left KPI force-limited, 2/10
      trials completed four revolutions in the time limit; 0.08 m, 10/10.
    - ``lead_soft_fraction`` in [0, 1]: the gate starts closing at (1 − f)·lead_max (0 = hard).
    - ``lead_measure``: "distance" (|r − x|) or "along_tangent" ((r − x)·tangent, ≥ 0 counts).
    - ``rho_min`` in [0, 1]: lower clip of ρ.
    - ``nominal_lead_max_s`` [s] > 0: the nominal reference given to the adaptation's tracking
      objective leads the conditioned phase by at most this much nominal time (the nominal
      phase itself, and progress, are not clipped).
    - ``stream_staleness_s`` [s] > 0: a stream whose newest target is older is stale.
    - ``ramp_s`` [s] > 0: rate ramps of the circle core and the replace() blend duration.
    """

    lead_max_m: Positive = 0.08
    lead_soft_fraction: Fraction = 0.5
    lead_measure: Literal["distance", "along_tangent"] = "along_tangent"
    rho_min: Fraction = 0.0
    nominal_lead_max_s: Positive = 1.0
    stream_staleness_s: Positive = 0.2
    ramp_s: Positive = 0.5
