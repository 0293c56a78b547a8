"""From a wire :class:`~kpid.wire.Contract` to what the kernel runs: motion cores and specs.

A contract is compiled once against the palm poses it starts from and the current frames: in
the lockstep at the cycle it is applied; in the daemon in the gateway, off the control loops,
against the pose the impedance process last published (:mod:`kpid.daemon.offloop_compile`; the
plan travels as plain data, :mod:`kpid.kernel.plan_codec`). What it builds:

- each hand with a motion gets a :class:`~kpid.kernel.motion.MotionCore` in the kernel's
  world frame (pelvis at the origin, gravity-aligned, pelvis heading), starting where the
  hand is; a hand without a motion holds its pose. :data:`MOTION_KINDS` holds each wire motion
  type's core builder (one ``@_builds(...)`` function per type, dispatched by :func:`build_core`);
- each :class:`~kpid.wire.Spec` becomes a :class:`~kpid.kernel.types.SpecDef` (its
  direction is resolved every cycle by :mod:`kpid.kernel.directions`).

Frames are given as ``(R, p)`` pairs mapping a frame into the kernel world
(``x_world = R @ x_frame + p``). ``pelvis`` and ``torso`` come from the kinematics;
``left_palm``/``right_palm`` are frozen at the motion's start, as the wire says; ``world``
is the simulator's (or an odometry) world when the backend knows it, otherwise the kernel
world at the moment the contract is applied.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from kpid.errors import KpidError
from kpid.kernel.motion import CircleCore, HoldCore, LineCore, MotionCore, StreamCore, WaypointsCore
from kpid.kernel.so3 import quat_wxyz_to_matrix
from kpid.kernel.types import HANDS, SpecDef
from kpid.wire import (
    CircleMotion,
    Contract,
    HoldMotion,
    LineMotion,
    StreamMotion,
    WaypointsMotion,
)

#: Speed at which a hold motion with a target approaches it [m/s] (mean speed of a min-jerk line).
HOLD_APPROACH_SPEED_M_S = 0.1
#: Angular speed at which a hold/line motion turns to a target orientation when it has no other duration [rad/s].
APPROACH_ANGULAR_SPEED_RAD_S = 0.5

Frame = tuple[np.ndarray, np.ndarray]  # (R (3,3), p (3,)): frame -> kernel world


class PlanError(KpidError):
    """A contract that passed wire validation cannot be run from the robot's current state."""

    def __init__(self, path: str, reason: str, value=None):
        self.path, self.reason, self.value = path, reason, value
        super().__init__(f"{path}: {reason}" + ("" if value is None else f" (got {value!r})"))


@dataclass
class ContractPlan:
    """A compiled contract: a core per hand (holds for hands without a motion) and the specs."""

    contract_id: str
    cores: dict[str, MotionCore]
    moving: dict[str, bool]  # hand had a motion in the contract
    specs: list[SpecDef]
    duration_s: float | None
    timeout_s: float | None
    #: True when no duration is set and a hand's motion is a hold or a stream, which run until the
    #: next contract: such a contract never completes by itself.
    open_ended: bool = False

    def s_end(self) -> float:
        """Nominal time until every moving hand's motion has ended [s] (inf if open-ended)."""
        ends = [c.s_end for h, c in self.cores.items() if self.moving[h]]
        return max(ends) if ends else 0.0


def identity_frame() -> Frame:
    return np.eye(3), np.zeros(3)


def _tf(frames: dict[str, Frame], name: str, path: str) -> Frame:
    try:
        return frames[name]
    except KeyError:
        raise PlanError(f"{path}.frame", f"frame {name!r} is not available now", sorted(frames)) from None


def _pos(frame: Frame, p) -> np.ndarray:
    R, t = frame
    return R @ np.asarray(p, dtype=float) + t


def _vec(frame: Frame, v) -> np.ndarray:
    return frame[0] @ np.asarray(v, dtype=float)


def _rot(frame: Frame, q_wxyz) -> np.ndarray | None:
    if q_wxyz is None:
        return None
    return frame[0] @ quat_wxyz_to_matrix(q_wxyz)


Builder = Callable[[Any, str, np.ndarray, np.ndarray, dict[str, Frame], float, str], MotionCore]


@dataclass(frozen=True)
class MotionKind:
    """How the kernel runs one wire motion type."""

    name: str  # the wire type tag (kpid.wire.MOTION_TYPES)
    wire: type  # its wire Struct (kpid.wire.motions)
    #: ``build(motion, hand, pos, rot, frames, t, path) -> MotionCore``: the core starting at the
    #: palm pose (pos, rot) at kernel time t [s]; ``path`` names the motion in errors.
    build: Builder
    #: The motion never ends by itself (a contract with it and no duration is open-ended).
    runs_on: bool = False


#: Wire motion type -> :class:`MotionKind`, filled by :func:`_builds`; must cover every
#: ``kpid.wire.MOTION_TYPES`` (tests/test_plan.py checks).
MOTION_KINDS: dict[str, MotionKind] = {}
_BY_WIRE: dict[type, MotionKind] = {}


def _builds(wire: type, *, runs_on: bool = False) -> Callable[[Builder], Builder]:
    """Register the decorated function as the core builder of the wire motion Struct ``wire``."""

    def register(build: Builder) -> Builder:
        kind = MotionKind(wire.__struct_config__.tag, wire, build, runs_on)
        if kind.name in MOTION_KINDS:
            raise ValueError(f"motion type {kind.name!r} has two core builders")
        MOTION_KINDS[kind.name] = _BY_WIRE[wire] = kind
        return build

    return register


@_builds(HoldMotion, runs_on=True)
def _hold(motion: HoldMotion, hand, pos, rot, frames, t, path) -> MotionCore:
    fr = _tf(frames, motion.frame, path)
    target = pos if motion.target_pos_m is None else _pos(fr, motion.target_pos_m)
    target_rot = _rot(fr, motion.target_quat_wxyz)
    if np.linalg.norm(target - pos) < 1e-6 and target_rot is None:
        return HoldCore(pos, rot)
    return LineCore.from_speed(pos, rot, target, target_rot, speed_m_s=HOLD_APPROACH_SPEED_M_S,
                               angular_speed_rad_s=APPROACH_ANGULAR_SPEED_RAD_S)


@_builds(LineMotion)
def _line(motion: LineMotion, hand, pos, rot, frames, t, path) -> MotionCore:
    fr = _tf(frames, motion.frame, path)
    target = _pos(fr, motion.target_pos_m) if motion.target_pos_m is not None else pos + _vec(fr, motion.offset_m)
    target_rot = _rot(fr, motion.target_quat_wxyz)
    if motion.duration_s is not None:
        return LineCore(pos, rot, target, target_rot, motion.duration_s)
    return LineCore.from_speed(pos, rot, target, target_rot, speed_m_s=motion.speed_m_s,
                               angular_speed_rad_s=APPROACH_ANGULAR_SPEED_RAD_S)


@_builds(CircleMotion)
def _circle(motion: CircleMotion, hand, pos, rot, frames, t, path) -> MotionCore:
    fr = _tf(frames, motion.frame, path)
    angle = motion.angle_rad if motion.angle_rad is not None else 2.0 * math.pi * motion.revolutions
    try:
        return CircleCore(_pos(fr, motion.centre_m), _vec(fr, motion.axis), pos, rot, radius=motion.radius_m,
                          total_angle_rad=angle, rate_rad_s=motion.rate_rad_s,
                          keep_orientation=motion.keep_orientation)
    except KpidError as exc:
        raise PlanError(f"{path}.centre_m", str(exc)) from None


@_builds(WaypointsMotion)
def _waypoints(motion: WaypointsMotion, hand, pos, rot, frames, t, path) -> MotionCore:
    fr = _tf(frames, motion.frame, path)
    wps, t_prev, p_prev = [], 0.0, pos
    for k, wp in enumerate(motion.waypoints):
        p = _pos(fr, wp.pos_m)
        if wp.time_s is not None:
            tk = wp.time_s
        else:
            tk = t_prev + max(float(np.linalg.norm(p - p_prev)) / wp.speed_m_s, 1e-3)
        if tk <= t_prev:
            raise PlanError(f"{path}.waypoints[{k}].time_s", "must be later than the previous waypoint", tk)
        wps.append((p, _rot(fr, wp.quat_wxyz), tk))
        t_prev, p_prev = tk, p
    return WaypointsCore(pos, rot, wps)


@_builds(StreamMotion, runs_on=True)
def _stream(motion: StreamMotion, hand, pos, rot, frames, t, path) -> MotionCore:
    return StreamCore(motion.staleness_s, pos, rot, t0=t)


def motion_kind(motion, path: str = "motions") -> MotionKind:
    """The :class:`MotionKind` of a wire motion; :class:`PlanError` for a type without a builder."""
    try:
        return _BY_WIRE[type(motion)]
    except KeyError:
        raise PlanError(path, f"unknown motion type {type(motion).__name__}") from None


def build_core(motion, hand: str, pos: np.ndarray, rot: np.ndarray, frames: dict[str, Frame], t: float,
               path: str = "") -> MotionCore:
    """The motion core of one wire motion, starting at the palm pose (pos, rot) at kernel time t [s]."""
    path = path or f"motions.{hand}"
    return motion_kind(motion, path).build(motion, hand, pos, rot, frames, t, path)


def compile_contract(contract: Contract, palms: dict[str, tuple[np.ndarray, np.ndarray]],
                     frames: dict[str, Frame], t: float) -> ContractPlan:
    """Compile a validated contract at kernel time t [s] from the current palm poses.

    ``palms[hand] = (pos (3,), rot (3,3))`` in the kernel world; ``frames`` maps frame names
    to ``(R, p)``. Raises :class:`PlanError` naming the field when the contract cannot run
    from here (e.g. a circle whose axis passes through the hand).
    """
    frames = dict(frames)
    for hand in HANDS:  # palm frames frozen at the start
        frames.setdefault(f"{hand}_palm", (palms[hand][1].copy(), palms[hand][0].copy()))
    cores, moving = {}, {}
    for hand in HANDS:
        motion = getattr(contract.motions, hand)
        pos, rot = palms[hand]
        moving[hand] = motion is not None
        cores[hand] = HoldCore(pos, rot) if motion is None else build_core(motion, hand, pos, rot, frames, t)
    specs = specs_from_contract(contract)
    runs_on = any(m is not None and motion_kind(m).runs_on for m in (getattr(contract.motions, h) for h in HANDS))
    return ContractPlan(contract.id, cores, moving, specs, contract.duration_s, contract.timeout_s,
                        open_ended=contract.duration_s is None and runs_on)


def specs_from_contract(contract: Contract) -> list[SpecDef]:
    """The contract's specs as the kernel sees them (they do not depend on the robot's state, so
    a process that only adapts, like the daemon's adaptation loop, can build them alone)."""
    return specs_from_wire(contract.specs)


def specs_from_wire(specs) -> list[SpecDef]:
    """:func:`specs_from_contract` of a contract's ``specs`` list (wire :class:`~kpid.wire.Spec`)."""
    return [
        SpecDef(
            index=i,
            hand=s.hand,
            space=s.space,
            requirement=s.requirement,
            f_min=s.force_range[0],
            f_max=s.force_range[1],
            channels=frozenset(s.channels),
            direction=s.direction,
            name=s.name or f"{i}",
            stiffness=s.stiffness,
        )
        for i, s in enumerate(specs)
    ]
