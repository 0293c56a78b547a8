"""The unit-norm rule of unit vectors and quaternions, and the marker that puts it on their types.

``UnitVector`` and ``Quaternion`` (:mod:`kpid.wire.common`) carry ``msgspec.Meta(extra=UNIT_VECTOR)``
(or ``UNIT_QUATERNION``): their components are bounded (±1.001, which also rejects inf and NaN),
and a vector of finite numbers that breaks that bound breaks the norm rule too. The type walker
(:mod:`kpid.wire.structural`) reports such a vector with the norm message below, not with the
component bound, and the rules (:mod:`kpid.wire.validate`) report the in-bound ones: one message,
``must be a unit vector``, for every non-unit vector.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from kpid.wire import limits as L

UNIT_KEY = "kpid_unit"
UNIT_VECTOR = {UNIT_KEY: "vector"}
UNIT_QUATERNION = {UNIT_KEY: "quaternion"}


def unit_kind(extra: Any) -> str | None:
    """``vector`` / ``quaternion`` for a type marked as a unit vector / quaternion, else None."""
    return extra.get(UNIT_KEY) if isinstance(extra, dict) else None


def finite_numbers(value: Any, n: int) -> bool:
    """``value`` is a list of ``n`` finite real numbers (not booleans)."""
    return (isinstance(value, (list, tuple)) and len(value) == n
            and all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in value))


def norm(v: Sequence[float]) -> float:
    return math.sqrt(math.fsum(float(x) * float(x) for x in v))


def unit_norm_issue(v: Sequence[float], what: str) -> str | None:
    """The reason a vector of finite numbers is not a unit ``what`` (vector, quaternion), or None."""
    n = norm(v)
    if abs(n - 1.0) <= L.UNIT_NORM_TOL:
        return None
    hint = ""
    if n > 1e-9:
        hint = "; normalised it would be [" + ", ".join(f"{x / n:.4f}" for x in v) + "]"
    return f"must be a unit {what}: its norm is {n:.6g}, allowed 1 ± {L.UNIT_NORM_TOL:g}{hint}"
