"""Small pure-Python vector and quaternion steps for streamed targets (no numpy: the client needs
only ``eclipse-zenoh``). Quaternions are (w, x, y, z)."""

from __future__ import annotations

import math
from typing import Sequence

Vec = Sequence[float]


def norm(v: Vec) -> float:
    return math.sqrt(sum(x * x for x in v))


def step_toward(cur: Vec, goal: Vec, max_step: float) -> list[float]:
    """``cur`` moved toward ``goal`` by at most ``max_step`` (Euclidean); ``goal`` when closer."""
    d = [g - c for c, g in zip(cur, goal)]
    n = norm(d)
    if n <= max_step or n == 0.0:
        return [float(g) for g in goal]
    s = max_step / n
    return [c + s * x for c, x in zip(cur, d)]


def quat_normalise(q: Vec) -> list[float]:
    n = norm(q)
    return [x / n for x in q] if n > 0.0 else [1.0, 0.0, 0.0, 0.0]


def quat_angle(a: Vec, b: Vec) -> float:
    """Angle [rad] of the rotation between unit quaternions ``a`` and ``b``."""
    dot = abs(sum(x * y for x, y in zip(a, b)))
    return 2.0 * math.acos(min(1.0, dot))


def slerp_toward(cur: Vec, goal: Vec, max_angle: float) -> list[float]:
    """``cur`` rotated toward ``goal`` by at most ``max_angle`` [rad] (unit quaternions, shortest way)."""
    a, b = quat_normalise(cur), quat_normalise(goal)
    dot = sum(x * y for x, y in zip(a, b))
    if dot < 0.0:
        b, dot = [-x for x in b], -dot
    angle = 2.0 * math.acos(min(1.0, dot))
    if angle <= max_angle or angle == 0.0:
        return b
    u = max_angle / angle
    half = math.acos(min(1.0, dot))
    s = math.sin(half)
    wa, wb = math.sin((1.0 - u) * half) / s, math.sin(u * half) / s
    return quat_normalise([wa * x + wb * y for x, y in zip(a, b)])
