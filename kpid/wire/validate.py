"""Validation beyond field types: the rules a contract or a reference must follow.

``decode_contract`` / ``decode_reference`` are what a receiver calls: they check types and
bounds (msgspec), then the rules below, collect every problem, and return the message with unit
vectors and quaternions normalised. ``validate_contract`` / ``validate_reference`` check a
message built in Python (or a dict) without changing it.

Every problem is listed in one rejection, in field order (:mod:`kpid.wire.order`): the type
problems of every field (:mod:`kpid.wire.structural`) and the rules of every part whose own
fields are well typed. A message with type errors is rebuilt field by field
(:mod:`kpid.wire.partial`), so a type error in one field never hides a rule broken by another
(a bad ``frame`` does not hide a non-unit ``axis`` of the same direction; a bad ``requirement``
does not hide an inverted force range).
"""

from __future__ import annotations

import math
from typing import Any

import msgspec

from kpid.errors import ValidationError
from kpid.wire import limits as L
from kpid.wire import paths, scan, structural
from kpid.wire.codec import (
    Data,
    cap_issues,
    enc_hook,
    encode,
    field_errors,
    loads_lenient,
)
from kpid.wire.common import HAND_NAMES
from kpid.wire.contract import Contract, Spec
from kpid.wire.directions import (
    AxisDirection,
    PlaneNormalDirection,
    PlaneTangentDirection,
    TangentDirection,
    TangentNormalDirection,
)
from kpid.wire.motions import (
    CircleMotion,
    HoldMotion,
    LineMotion,
    WaypointsMotion,
)
from kpid.wire.norms import finite_numbers, unit_norm_issue
from kpid.wire.order import in_field_order
from kpid.wire.partial import BROKEN, ok, partial
from kpid.wire.reference import Reference
from kpid.wire.reply import FieldError, SubmitReply

Issues = list[tuple[str, str]]

_KIND = {
    TangentDirection: "tangent",
    TangentNormalDirection: "tangent_normal",
    PlaneTangentDirection: "plane_tangent",
    PlaneNormalDirection: "plane_normal",
    AxisDirection: "axis",
}
_SUBSPACE = (TangentNormalDirection, PlaneTangentDirection)
_TRAJECTORY = (TangentDirection, TangentNormalDirection)


# ----------------------------------------------------------------------------- public API


def decode_contract(data: Data, safety: Any = None) -> Contract:
    """Decode and fully validate a JSON contract; unit vectors and quaternions come back normalised.

    Raises ValidationError listing every (path, reason) in field order, e.g.
    ``("specs[0].channels", "must not be empty")``: type and bound problems and the cross-field
    rules together, the rules checked on every part whose own fields are well typed. At most
    MAX_ISSUES are listed, then a count.

    ``safety``: the daemon's ``[safety]`` table (:class:`kpid.kernel.safety_params.SafetyParams`,
    or anything with ``max_palm_speed_m_s`` and ``max_wrench_n``); when given, nominal speeds above
    its palm-speed limit and translational force bounds beyond its wrench limit are rejected too
    (the other acceptance limits of :mod:`kpid.wire.limits` apply always).
    """
    return _decode(data, Contract, _contract_issues_with(safety))


def validate_contract(c: Contract | dict, safety: Any = None) -> list[FieldError]:
    """Every problem of ``c`` (types, bounds and rules) in field order; empty = valid. ``c`` is not
    modified. ``safety``: as for :func:`decode_contract`."""
    return _validate(c, Contract, _contract_issues_with(safety))


def check_contract(c: Contract | dict, safety: Any = None) -> Contract:
    """Validate ``c`` (a Contract built in Python, or a dict) and return a normalised copy.

    Raises ValidationError with every problem. ``safety``: as for :func:`decode_contract`.
    """
    try:
        data = encode(c)
    except (TypeError, NotImplementedError) as e:
        raise ValidationError([(paths.ROOT, f"cannot be encoded: {e}")]) from None
    return decode_contract(data, safety)


def decode_reference(data: Data) -> Reference:
    """Decode and validate a streamed Reference; the quaternion comes back normalised."""
    return _decode(data, Reference, _reference_issues)


def validate_reference(r: Reference | dict) -> list[FieldError]:
    """Every problem of ``r`` in field order; empty = valid. ``r`` is not modified."""
    return _validate(r, Reference, _reference_issues)


def accept_contract(data: Data, safety: Any = None) -> tuple[Contract | None, SubmitReply]:
    """What the submit queryable answers: the decoded contract and an accepting reply, or None and
    a reply listing every problem (with the contract's id when it could be read). ``safety``: the
    daemon's ``[safety]`` table, as for :func:`decode_contract`."""
    try:
        c = decode_contract(data, safety)
    except ValidationError as e:
        return None, SubmitReply(accepted=False, id=_best_effort_id(data), errors=field_errors(e.issues))
    return c, SubmitReply(accepted=True, id=c.id)


# ----------------------------------------------------------------------------- one path for all problems


def _decode(data: Data, type_: type, issues_of) -> Any:
    """``data`` decoded as ``type_`` and normalised, or ValidationError with every problem."""
    if len(data) > L.MAX_MESSAGE_BYTES:
        raise ValidationError([(paths.ROOT, f"message too large: {len(data)} bytes, at most {L.MAX_MESSAGE_BYTES}")])
    try:
        msg = msgspec.json.decode(data, type=type_)
    except msgspec.ValidationError as first:
        # too deep, NaN/Infinity, bad UTF-8 or a lone surrogate: named by field, before json.loads
        # (which recurses and accepts NaN) sees it
        early = scan.scan(data)
        if early:
            raise ValidationError(cap_issues(early)) from None
        try:
            raw = loads_lenient(data)
        except (ValueError, UnicodeDecodeError, RecursionError) as e:
            raise ValidationError([(scan.decode_error_at(data, str(e)), f"not valid JSON: {e}")]) from None
        found = issues_of(raw, None) or [paths.from_msgspec(paths.ROOT, str(first))]
        raise ValidationError(cap_issues(found)) from None
    except (msgspec.DecodeError, RecursionError) as e:
        early = scan.scan(data)
        if early:
            raise ValidationError(cap_issues(early)) from None
        raise ValidationError([(scan.decode_error_at(data, str(e)), f"not valid JSON: {e}")]) from None
    issues = issues_of(None, msg, normalise=True)
    if issues:
        raise ValidationError(cap_issues(issues))
    return msg


def _validate(msg: Any, type_: type, issues_of) -> list[FieldError]:
    try:
        raw = msgspec.to_builtins(msg, enc_hook=enc_hook)
    except (TypeError, NotImplementedError) as e:
        return field_errors([(paths.ROOT, f"cannot be encoded: {e}")])
    try:
        typed = msgspec.convert(raw, type_)
    except msgspec.ValidationError as first:
        return field_errors(issues_of(raw, None) or [paths.from_msgspec(paths.ROOT, str(first))])
    return field_errors(issues_of(raw, typed))


def _all_issues(raw: Any, typed: Any, type_: type, rules, normalise: bool) -> Issues:
    """Type problems of ``raw`` (when ``typed`` is None) and the rules of the (partial) message, in
    field order."""
    if typed is not None:
        found = rules(typed, normalise)
        return in_field_order(found, raw if raw is not None else msgspec.to_builtins(typed, enc_hook=enc_hook), type_) \
            if len(found) > 1 else found
    found = structural.collect(raw, type_)
    part = partial(raw, type_)
    if ok(part):
        found = found + rules(part, False)
    return in_field_order(found, raw, type_)


def _contract_issues(raw: Any, typed: Contract | None, normalise: bool = False) -> Issues:
    return _all_issues(raw, typed, Contract, _contract_rules_of, normalise)


def _contract_issues_with(safety: Any):
    if safety is None:
        return _contract_issues

    def issues(raw: Any, typed: Contract | None, normalise: bool = False) -> Issues:
        return _all_issues(raw, typed, Contract, lambda c, n: contract_rules(c, normalise=n, safety=safety), normalise)

    return issues


def _reference_issues(raw: Any, typed: Reference | None, normalise: bool = False) -> Issues:
    return _all_issues(raw, typed, Reference, reference_rules, normalise)


def _contract_rules_of(c: Contract, normalise: bool) -> Issues:
    return contract_rules(c, normalise=normalise)


def _best_effort_id(data: Data) -> str | None:
    try:
        raw = loads_lenient(data)
    except (ValueError, UnicodeDecodeError, RecursionError):
        return None
    ident = raw.get("id") if isinstance(raw, dict) else None
    return ident if isinstance(ident, str) and len(ident) <= L.ID_MAX_LEN and scan.printable(ident) == ident else None


# ----------------------------------------------------------------------------- rules
#
# Every rule reads only fields that are well typed: on a message rebuilt by kpid.wire.partial a
# field may be BROKEN (its type problem is already reported), and the rules that need it skip.


def _version(version: Any, out: Issues) -> None:
    if isinstance(version, int) and version > L.WIRE_VERSION:
        out.append(("version", f"version {version} is newer than this kpid reads (up to {L.WIRE_VERSION})"))


def _unit(owner: Any, attr: str, path: str, what: str, normalise: bool, out: Issues) -> None:
    """Check that ``owner.attr`` has norm 1 within the tolerance; normalise it in place if asked."""
    v = getattr(owner, attr)
    if v is None or not finite_numbers(v, len(v) if isinstance(v, tuple) else -1):
        return
    reason = unit_norm_issue(v, what)
    if reason is not None:
        out.append((path, reason))
        return
    n = math.sqrt(math.fsum(x * x for x in v))
    if normalise and n != 1.0:
        setattr(owner, attr, tuple(x / n for x in v))


def _exactly_one(owner: Any, a: str, b: str, path: str, out: Issues) -> None:
    """Exactly one of two optional fields is given (an ill-typed value counts as given)."""
    va, vb = getattr(owner, a), getattr(owner, b)
    if va is None and vb is None:
        out.append((paths.join(path, a), f"give exactly one of {a} or {b} (neither is given)"))
    elif va is not None and vb is not None:
        out.append((paths.join(path, b), f"give exactly one of {a} or {b}, not both"))


def _motion_rules(m: Any, path: str, normalise: bool, out: Issues) -> None:
    if isinstance(m, HoldMotion):
        _unit(m, "target_quat_wxyz", paths.join(path, "target_quat_wxyz"), "quaternion", normalise, out)
    elif isinstance(m, LineMotion):
        _exactly_one(m, "target_pos_m", "offset_m", path, out)
        _exactly_one(m, "speed_m_s", "duration_s", path, out)
        if finite_numbers(m.offset_m, 3) and math.fsum(x * x for x in m.offset_m) < 1e-12:
            out.append((paths.join(path, "offset_m"), "must not be zero"))
        _unit(m, "target_quat_wxyz", paths.join(path, "target_quat_wxyz"), "quaternion", normalise, out)
    elif isinstance(m, CircleMotion):
        _unit(m, "axis", paths.join(path, "axis"), "vector", normalise, out)
        _exactly_one(m, "revolutions", "angle_rad", path, out)
    elif isinstance(m, WaypointsMotion) and isinstance(m.waypoints, list):
        _waypoint_rules(m, paths.join(path, "waypoints"), normalise, out)


def _waypoint_rules(m: WaypointsMotion, path: str, normalise: bool, out: Issues) -> None:
    timing: str | None = None
    last_t: float | None = None
    for i, w in enumerate(m.waypoints):
        if not ok(w):
            continue
        wp = paths.index(path, i)
        _unit(w, "quat_wxyz", paths.join(wp, "quat_wxyz"), "quaternion", normalise, out)
        has_t, has_v = w.time_s is not None, w.speed_m_s is not None
        if has_t == has_v:
            _exactly_one(w, "time_s", "speed_m_s", wp, out)
            continue
        this = "time_s" if has_t else "speed_m_s"
        if timing is None:
            timing = this
        elif this != timing:
            out.append(
                (paths.join(wp, this), f"all waypoints must use the same timing; earlier waypoints use {timing}")
            )
            continue
        if has_t and ok(w.time_s):
            if last_t is not None and w.time_s <= last_t:
                out.append(
                    (paths.join(wp, "time_s"), f"must be greater than the previous waypoint's time_s ({last_t:g} s)")
                )
            last_t = w.time_s if last_t is None else max(last_t, w.time_s)


def _direction_rules(s: Spec, p: str, motion: Any, normalise: bool, out: Issues) -> None:
    d = s.direction
    if isinstance(d, AxisDirection):
        _unit(d, "axis", f"{p}.direction.axis", "vector", normalise, out)
    elif isinstance(d, (PlaneNormalDirection, PlaneTangentDirection)):
        _unit(d, "normal", f"{p}.direction.normal", "vector", normalise, out)
    elif isinstance(d, _TRAJECTORY):
        kind = _KIND[type(d)]
        if s.space == "rotational":
            out.append(
                (f"{p}.direction.kind", f"{kind!r} is not allowed for rotational specs; use axis, plane_normal or plane_tangent (a rotation has no trajectory tangent)")
            )
        elif isinstance(motion, HoldMotion):
            out.append(
                (f"{p}.direction.kind", f"{kind!r} needs a moving motion, but motions.{s.hand} is 'hold'; use an axis or plane direction")
            )


def _force_rules(s: Spec, p: str, out: Issues) -> None:
    if not ok(s.force_range):
        return
    lo, hi = (b if ok(b) else None for b in s.force_range)
    if s.space == "rotational":
        for j, b in enumerate((lo, hi)):
            if b is not None and abs(b) > L.PALM_TORQUE_MAX_NM:
                out.append((f"{p}.force_range[{j}]", (f"a torque bound must be within ±{L.PALM_TORQUE_MAX_NM:g} N·m "
                                                      f"(the most the G1's wrist motors can hold at the palm), got {b:g}")))
    if isinstance(s.direction, _SUBSPACE):
        for j, b in enumerate((lo, hi)):
            if b is not None and b < 0:
                out.append(
                    (f"{p}.force_range[{j}]", f"bounds on a 2-D subspace apply to the force's norm, so they must be >= 0 (or null), got {b:g}")
                )
    broken = not all(ok(b) for b in s.force_range)
    if lo is not None and hi is not None and lo > hi:
        out.append((f"{p}.force_range", f"f_min ({lo:g}) must be <= f_max ({hi:g})"))
    if s.requirement == "constrained" and lo is None and hi is None and not broken:
        out.append((f"{p}.force_range", "a constrained spec needs at least one force bound (both are null)"))


def _spec_rules(s: Spec, i: int, motion: Any, normalise: bool, names: dict[str, int], out: Issues) -> None:
    """Rules of spec ``i``; ``motion`` is its hand's motion (None = none, BROKEN = unreadable or
    the hand itself is)."""
    p = f"specs[{i}]"
    if motion is None:
        out.append(
            (f"{p}.hand", f"hand {s.hand!r} has no motion in this contract (motions.{s.hand} is null); give it a motion or drop the spec")
        )
    if ok(s.direction):
        _direction_rules(s, p, motion, normalise, out)
    _force_rules(s, p, out)
    if ok(s.stiffness) and s.stiffness is not None and s.space == "rotational" and s.stiffness > L.STIFFNESS_MAX_NM_RAD:
        out.append((f"{p}.stiffness", f"a rotational stiffness must be <= {L.STIFFNESS_MAX_NM_RAD:g} N·m/rad, got {s.stiffness:g}"))

    if isinstance(s.channels, list):
        seen: set[str] = set()
        for j, ch in enumerate(s.channels):
            if not ok(ch):
                continue
            if ch in seen:
                out.append((f"{p}.channels[{j}]", f"duplicate channel {ch!r}"))
            seen.add(ch)

    if ok(s.name) and s.name is not None:
        if s.name in names:
            out.append((f"{p}.name", f"duplicate spec name {s.name!r} (also specs[{names[s.name]}])"))
        else:
            names[s.name] = i


def _rules(
    version: Any,
    motions: dict[str, Any],
    specs: Any,
    duration_s: Any,
    timeout_s: Any,
    normalise: bool,
    safety: Any = None,
) -> Issues:
    out: Issues = []
    _version(version, out)
    if all(motions[h] is None for h in HAND_NAMES):
        out.append(("motions", "at least one hand needs a motion (motions.left or motions.right)"))
    for hand in HAND_NAMES:
        motion = motions[hand]
        if motion is not None and ok(motion):
            _motion_rules(motion, f"motions.{hand}", normalise, out)
    if ok(duration_s) and ok(timeout_s) and duration_s is not None and timeout_s is not None and timeout_s < duration_s:
        out.append(("timeout_s", f"must be >= duration_s ({duration_s:g} s), got {timeout_s:g} s"))
    for name, v in (("duration_s", duration_s), ("timeout_s", timeout_s)):
        if ok(v) and v is not None and v < L.TIME_MIN_S:
            out.append((name, f"must be >= {L.TIME_MIN_S:g} s (five 500 Hz ticks), got {v:g} s"))
    names: dict[str, int] = {}
    for i, s in enumerate(specs if isinstance(specs, list) else ()):
        if ok(s):
            _spec_rules(s, i, motions.get(s.hand, BROKEN) if ok(s.hand) else BROKEN, normalise, names, out)
    for hand in HAND_NAMES:
        motion = motions[hand]
        if motion is not None and ok(motion):
            _physical_rules(motion, f"motions.{hand}", safety, out)
    if safety is not None:
        for i, s in enumerate(specs if isinstance(specs, list) else ()):
            if ok(s) and ok(s.space) and s.space == "translational" and ok(s.force_range):
                for j, b in enumerate(s.force_range):
                    if ok(b) and b is not None and abs(b) > safety.max_wrench_n:
                        out.append((f"specs[{i}].force_range[{j}]",
                                    (f"|bound| must be <= the safety wrench limit {safety.max_wrench_n:g} N "
                                    f"([safety] max_wrench_n: the robot faults above it), got {b:g} N")))
    return out


# ----------------------------------------------------------------------------- acceptance limits
#
# What the robot cannot or must not do (issue 15 §2; the values and their reasons are in
# kpid.wire.limits). Positions in a palm frame are relative to where the palm will be, unknown
# here: they get only the workspace-span bound.

_BODY_FRAMES = ("pelvis", "world", "torso")


def _norm3(v: Any) -> float | None:
    return math.sqrt(math.fsum(x * x for x in v)) if finite_numbers(v, 3) else None


def _reach(frame: Any, v: Any, path: str, out: Issues, what: str = "position") -> None:
    n = _norm3(v) if ok(v) and v is not None else None
    if n is None or not ok(frame):
        return
    if frame in _BODY_FRAMES and n > L.REACH_RADIUS_M:
        out.append((path, (f"{what} is {n:.3g} m from the pelvis origin, beyond the arm's reach "
                          f"({L.REACH_RADIUS_M:g} m in the {frame} frame)")))
    elif frame not in _BODY_FRAMES and n > 2 * L.REACH_RADIUS_M:
        out.append((path, (f"{what} is {n:.3g} m from the palm, more than the arms' workspace spans "
                          f"({2 * L.REACH_RADIUS_M:g} m)")))


def _speed(v: Any, path: str, safety: Any, out: Issues, what: str = "speed_m_s", peak: float = 1.0) -> None:
    """``v`` (a nominal speed) >= the slowest accepted, and, with ``safety``, its peak (``peak`` x
    ``v``: 1.875 for a minimum-jerk line, whose ``speed_m_s`` is the mean) <= the palm-speed limit."""
    if not ok(v) or v is None:
        return
    if v < L.SPEED_MIN_M_S:
        out.append((path, f"{what} must be >= {L.SPEED_MIN_M_S:g} m/s, got {v:g} m/s"))
    elif safety is not None and v * peak > safety.max_palm_speed_m_s:
        how = f"{v:.3g} m/s" if peak == 1.0 else (
            f"{v:.3g} m/s (the mean of a minimum-jerk profile) peaks at {peak:g} x that, {v * peak:.3g} m/s, which")
        out.append((path, (f"{what} {how} is above the safety palm-speed limit "
                          f"{safety.max_palm_speed_m_s:g} m/s ([safety] max_palm_speed_m_s)")))


def _motion_time(v: Any, path: str, out: Issues, what: str) -> None:
    if ok(v) and v is not None and v > L.MOTION_DURATION_MAX_S:
        out.append((path, f"{what} must be <= {L.MOTION_DURATION_MAX_S:g} s (longest accepted motion), got {v:g} s"))


def _physical_rules(m: Any, path: str, safety: Any, out: Issues) -> None:
    frame = getattr(m, "frame", None)
    if isinstance(m, HoldMotion):
        _reach(frame, m.target_pos_m, paths.join(path, "target_pos_m"), out, "target")
    elif isinstance(m, LineMotion):
        _reach(frame, m.target_pos_m, paths.join(path, "target_pos_m"), out, "target")
        _reach("left_palm", m.offset_m, paths.join(path, "offset_m"), out, "offset")
        _speed(m.speed_m_s, paths.join(path, "speed_m_s"), safety, out, peak=L.MIN_JERK_PEAK)
        d = m.duration_s
        if ok(d) and d is not None:
            if d < L.TIME_MIN_S:
                out.append((paths.join(path, "duration_s"), f"must be >= {L.TIME_MIN_S:g} s, got {d:g} s"))
            _motion_time(d, paths.join(path, "duration_s"), out, "duration_s")
            off = _norm3(m.offset_m) if ok(m.offset_m) and m.offset_m is not None else None
            pk = L.MIN_JERK_PEAK
            if off is not None and safety is not None and d > 0 and pk * off / d > safety.max_palm_speed_m_s:
                out.append((paths.join(path, "duration_s"),
                            (f"the offset's {off:.3g} m in {d:g} s is {off / d:.3g} m/s on average and peaks at "
                             f"{pk:g} x that, {pk * off / d:.3g} m/s (minimum jerk), above the safety "
                             f"palm-speed limit {safety.max_palm_speed_m_s:g} m/s ([safety] max_palm_speed_m_s)")))
    elif isinstance(m, CircleMotion):
        c = _norm3(m.centre_m) if ok(m.centre_m) else None
        r = m.radius_m if ok(m.radius_m) else None
        if ok(frame) and frame in _BODY_FRAMES and c is not None:
            if c > L.REACH_RADIUS_M:
                _reach(frame, m.centre_m, paths.join(path, "centre_m"), out, "centre")
            elif r is not None and c + r > L.REACH_RADIUS_M:
                out.append((paths.join(path, "radius_m"),
                            (f"the circle reaches {c + r:.3g} m from the pelvis origin (centre {c:.3g} m + radius "
                            f"{r:g} m), beyond the arm's reach ({L.REACH_RADIUS_M:g} m)")))
        elif ok(frame) and c is not None:
            _reach(frame, m.centre_m, paths.join(path, "centre_m"), out, "centre")
        rate = m.rate_rad_s if ok(m.rate_rad_s) else None
        if r is None and m.radius_m is None:
            r = _geometric_radius(m, frame, c, rate, path, safety, out)
        elif r is not None and ok(frame) and frame not in _BODY_FRAMES:
            d = _axis_distance(m)  # the palm starts at the origin, d from the axis: the path spans d + r
            if d is not None and d + r > 2 * L.REACH_RADIUS_M:
                out.append((paths.join(path, "radius_m"),
                            (f"the circle reaches {d + r:.3g} m from where the palm starts (its distance to the axis "
                             f"{d:.3g} m + radius {r:g} m), more than the arms' workspace spans "
                             f"({2 * L.REACH_RADIUS_M:g} m)")))
        if rate is not None and r is not None and safety is not None and r * rate > safety.max_palm_speed_m_s:
            out.append((paths.join(path, "rate_rad_s"),
                        (f"radius {r:g} m at {rate:g} rad/s is {r * rate:.3g} m/s, above the safety palm-speed limit "
                        f"{safety.max_palm_speed_m_s:g} m/s ([safety] max_palm_speed_m_s)")))
        ang = m.angle_rad if ok(m.angle_rad) and m.angle_rad is not None else (
            2 * math.pi * m.revolutions if ok(m.revolutions) and m.revolutions is not None else None)
        if rate is not None and ang is not None and rate > 0 and ang / rate > L.MOTION_DURATION_MAX_S:
            out.append((paths.join(path, "rate_rad_s"),
                        (f"the circle would take {ang / rate:.4g} s ({ang:.4g} rad at {rate:g} rad/s), more than the "
                        f"longest accepted motion ({L.MOTION_DURATION_MAX_S:g} s)")))
    elif isinstance(m, WaypointsMotion) and isinstance(m.waypoints, list):
        _waypoint_limits(m, paths.join(path, "waypoints"), frame, safety, out)


def _axis_distance(m: CircleMotion) -> float | None:
    """Distance [m] of the frame's origin from the circle's axis line (None when unreadable)."""
    if not (ok(m.centre_m) and ok(m.axis) and finite_numbers(m.centre_m, 3) and finite_numbers(m.axis, 3)):
        return None
    n = _norm3(m.axis)
    if not n:
        return None
    a = [x / n for x in m.axis]
    along = math.fsum(ci * ai for ci, ai in zip(m.centre_m, a))
    return math.sqrt(max(0.0, math.fsum(ci * ci for ci in m.centre_m) - along * along))


def _geometric_radius(m: CircleMotion, frame: Any, c: float | None, rate: float | None, path: str,
                      safety: Any, out: Issues) -> float | None:
    """A circle with no ``radius_m`` takes the palm's start distance to its axis. In a palm frame
    the palm starts at the origin, so that radius is known here: it must be >= the smallest circle
    and <= the largest radius, and returned (for the speed check). In a body frame only bounds are
    known: the palm is within PALM_REACH_M of the origin, so the radius is at least the axis's
    distance from the origin minus that; a rate at which even that radius is too fast is rejected.
    """
    d = _axis_distance(m)
    if d is None or not ok(frame):
        return None
    where = paths.join(path, "centre_m")
    if frame not in _BODY_FRAMES:
        if d < L.CIRCLE_RADIUS_MIN_M:
            out.append((where, (f"with no radius_m the radius is the palm's distance to the axis, here {d:.3g} m "
                                f"(the axis passes through the palm, at the origin of the {frame} frame); it must be "
                                f">= {L.CIRCLE_RADIUS_MIN_M:g} m: move the centre off the palm or give radius_m")))
            return None
        if d > L.RADIUS_MAX_M:
            out.append((where, (f"with no radius_m the radius is the palm's distance to the axis, here {d:.3g} m, "
                                f"more than the largest radius {L.RADIUS_MAX_M:g} m")))
            return None
        return d
    r_min = d - L.PALM_REACH_M
    if rate is not None and safety is not None and r_min > 0 and r_min * rate > safety.max_palm_speed_m_s:
        out.append((paths.join(path, "rate_rad_s"),
                    (f"with no radius_m the radius is the palm's distance to the axis, at least {r_min:.3g} m here "
                     f"(the axis is {d:.3g} m from the {frame} origin, a palm at most {L.PALM_REACH_M:g} m); "
                     f"at {rate:g} rad/s that is at least {r_min * rate:.3g} m/s, above the safety palm-speed "
                     f"limit {safety.max_palm_speed_m_s:g} m/s ([safety] max_palm_speed_m_s)")))
    return None


def _waypoint_limits(m: WaypointsMotion, path: str, frame: Any, safety: Any, out: Issues) -> None:
    total, prev_p, prev_t = 0.0, None, None
    for i, w in enumerate(m.waypoints):
        if not ok(w):
            prev_p = prev_t = None
            continue
        wp = paths.index(path, i)
        _reach(frame, w.pos_m, paths.join(wp, "pos_m"), out)
        p = w.pos_m if ok(w.pos_m) and finite_numbers(w.pos_m, 3) else None
        _speed(w.speed_m_s, paths.join(wp, "speed_m_s"), safety, out)
        _motion_time(w.time_s, paths.join(wp, "time_s"), out, "time_s")
        t = w.time_s if ok(w.time_s) else None
        if p is not None and prev_p is not None:
            dist = math.dist(p, prev_p)
            if t is not None and prev_t is not None and t > prev_t and safety is not None \
                    and dist / (t - prev_t) > safety.max_palm_speed_m_s:
                out.append((paths.join(wp, "time_s"),
                            (f"{dist:.3g} m from the previous waypoint in {t - prev_t:.3g} s is {dist / (t - prev_t):.3g} m/s, "
                            f"above the safety palm-speed limit {safety.max_palm_speed_m_s:g} m/s ([safety] max_palm_speed_m_s)")))
            v = w.speed_m_s if ok(w.speed_m_s) else None
            if v is not None and v >= L.SPEED_MIN_M_S:
                total += dist / v
                if total > L.MOTION_DURATION_MAX_S:
                    out.append((paths.join(wp, "speed_m_s"),
                                (f"the path would take at least {total:.4g} s to here, more than the longest accepted "
                                f"motion ({L.MOTION_DURATION_MAX_S:g} s)")))
                    total = -math.inf  # report once
        prev_p, prev_t = p, t


def contract_rules(c: Contract, normalise: bool = False, safety: Any = None) -> Issues:
    """(path, reason) for every rule ``c`` breaks. ``c`` is a decoded Contract, or one rebuilt by
    :func:`kpid.wire.partial.partial` (its ill-typed fields are BROKEN and skipped).

    With ``normalise=True``, unit vectors and quaternions within tolerance are normalised in place.
    """
    m = c.motions
    motions = {"left": m.left, "right": m.right} if ok(m) else {h: BROKEN for h in HAND_NAMES}
    return _rules(c.version, motions, c.specs, c.duration_s, c.timeout_s, normalise, safety)


def partial_contract_rules(raw: Any) -> Issues:
    """The rules, applied to the parts of a contract (builtins) whose fields pass their type checks.

    Used when some fields have type errors, so that one rejection lists the rule violations of the
    well-typed parts too.
    """
    c = partial(raw, Contract)
    return contract_rules(c, normalise=False) if ok(c) else []


def reference_rules(r: Reference, normalise: bool = False) -> Issues:
    """(path, reason) for every rule ``r`` breaks; normalises the quaternion in place if asked."""
    out: Issues = []
    _version(r.version, out)
    _unit(r, "quat_wxyz", "quat_wxyz", "quaternion", normalise, out)
    _reach(getattr(r, "frame", None), r.pos_m, "pos_m", out, "target")
    return out
