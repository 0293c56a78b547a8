"""Parameters of the reference step (:class:`MotionParams`, the ``[motion]`` table).

Apart from :mod:`kpid.kernel.reference` (which re-exports it) so that reading a configuration
does not import numpy.
"""

from __future__ import annotations

from typing import Literal

from kpid.params import Fraction, NonNegative, Params, Positive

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
    - ``stream_max_step_m`` [m] > 0: a streamed target farther than this from the current
      reference moves the reference only this far toward it. A teleop sender at 50 Hz moving a
      hand at 1 m/s sends targets 2 cm apart; 0.10 m leaves room for a 20 Hz sender or a
      dropped message, and a larger jump is a glitch or a sender that did not start from the
      hand (a 5 m target moves the reference 10 cm, no more).
    - ``stream_max_speed_m_s`` [m/s] > 0: the reference moves toward a new target no faster.
      1.0 m/s is about a brisk human hand motion and stays under ``[safety]
      max_palm_speed_m_s`` (1.5 m/s), leaving the palm room to catch up without tripping it.
    - ``stream_max_rate_rad_s`` [rad/s] > 0: likewise for the palm's rotation (3 rad/s ≈
      170°/s, well within the wrist joints' speed).
    - ``stream_future_s`` [s] ≥ 0: a target whose ``t_ns`` is later than now by more than this is
      dropped (``t_ns`` is the daemon host's monotonic clock; 20 ms allows for jitter).
      A target older than its motion's ``staleness_s`` when it arrives is dropped as stale.
    """

    lead_max_m: Positive = 0.08
    lead_soft_fraction: Fraction = 0.5
    lead_measure: Literal["distance", "along_tangent"] = "along_tangent"
    rho_min: Fraction = 0.0
    nominal_lead_max_s: Positive = 1.0
    stream_staleness_s: Positive = 0.2
    ramp_s: Positive = 0.5
    stream_max_step_m: Positive = 0.10
    stream_max_speed_m_s: Positive = 1.0
    stream_max_rate_rad_s: Positive = 3.0
    stream_future_s: NonNegative = 0.02
