"""kpid.wire: message round trips, contract/reference validation with field paths, key expressions."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import numpy as np
import pytest

from kpid.errors import KpidError, ValidationError
from kpid.wire import (
    MESSAGE_TYPES,
    AdaptationState,
    AxisDirection,
    CircleMotion,
    Contract,
    Event,
    FieldError,
    HandMotions,
    HandState,
    HandStates,
    InteractionState,
    Keys,
    LineMotion,
    LoopStatus,
    ModeCommand,
    ModeReply,
    Reference,
    Spec,
    SpecState,
    Status,
    StepCost,
    SubmitReply,
    TangentDirection,
    accept_contract,
    check_contract,
    check_robot_name,
    decode,
    decode_contract,
    decode_reference,
    encode,
    validate_contract,
    validate_reference,
)
from kpid.wire import limits

EXAMPLES = Path(__file__).resolve().parents[1] / "schemas" / "examples"


def example_bytes(name: str) -> bytes:
    return (EXAMPLES / name).read_bytes()


def winch() -> dict:
    return json.loads(example_bytes("winch_contract.json"))


def box() -> dict:
    return json.loads(example_bytes("box_contract.json"))


def writing() -> dict:
    return json.loads(example_bytes("writing_contract.json"))


def issues_of(data: bytes | str) -> list[tuple[str, str]]:
    with pytest.raises(ValidationError) as info:
        decode_contract(data)
    return info.value.issues


def paths_of(data: bytes | str) -> list[str]:
    return [p for p, _ in issues_of(data)]


# ----------------------------------------------------------------------------- round trips


def _hand_state(x: float) -> HandState:
    diag = (300.0, 310.0, 320.0, 5.0, 6.0, 7.0)
    return HandState(
        active=True,
        nominal_pos_m=(x, -0.2, 0.1),
        nominal_quat_wxyz=(1.0, 0.0, 0.0, 0.0),
        reference_pos_m=(x, -0.2, 0.11),
        reference_quat_wxyz=(1.0, 0.0, 0.0, 0.0),
        palm_pos_m=(x + 0.01, -0.2, 0.1),
        palm_quat_wxyz=(0.9962, 0.0, 0.0872, 0.0),
        palm_twist=(0.1, 0.0, 0.0, 0.0, 0.2, 0.0),
        wrench_est_world=(1.5, -2.0, 3.25, 0.1, 0.0, -0.1),
        stiffness=[diag[i] if i == j else 0.5 for i in range(6) for j in range(6)],
        stiffness_diag=diag,
        damping=[1.0] * 36,
        damping_diag=(1.0,) * 6,
        rho=0.8,
        feedforward_world=(0.0, 0.0, 5.0, 0.0, 0.0, 0.0),
    )


def _one_of_each() -> list:
    return [
        decode_contract(example_bytes("winch_contract.json")),
        decode_contract(example_bytes("box_contract.json")),
        decode_contract(example_bytes("writing_contract.json")),
        decode_contract(example_bytes("teleop_contract.json")),
        decode_reference(example_bytes("teleop_reference.json")),
        InteractionState(
            t_ns=10_000_000,
            seq=7,
            mode="active",
            contract_id="winch-1",
            phase_s=1.25,
            progress=0.1,
            hands=HandStates(left=_hand_state(0.3), right=_hand_state(0.4)),
            specs=[
                SpecState(
                    index=0, name="a", hand="right", direction_world=(1.0, 0.0, 0.0), force_measured=3.0,
                    force_predicted=3.5, f_min=None, f_max=25.0, band_held=True,
                ),
                SpecState(
                    index=1, hand="left", space="rotational", force_measured=0.2, force_predicted=0.1,
                    f_min=0.5, f_max=1.0, band_held=False, unattainable=True,
                ),
            ],
            adaptation=AdaptationState(status="clipped", method="qp", solver="daqp", solve_time_s=1.5e-5),
        ),
        Event(kind="mode_changed", t_ns=5, reason="enabled", detail={"from": "idle", "to": "hold"}),
        Event(
            kind="rejected", t_ns=6, contract_id="x", reason="invalid",
            errors=[FieldError(path="specs[0].channels", reason="must not be empty")],
        ),
        Status(
            robot="g1", mode="idle", backend="mujoco", model_path="builtin:g1",
            loops={"impedance": LoopStatus(target_rate_hz=500.0, rate_hz=499.0, ticks=10, deadline_misses=1,
                                           step_cost=StepCost(mean_us=1.0, p50_us=1.0, p99_us=2.0, max_us=3.0))},
            log_file=None, versions={"kpid": "0.1.0"}, uptime_s=1.5,
        ),
        ModeCommand(reason="test"),
        ModeCommand(),
        ModeReply(ok=False, mode="fault", reason="reset first"),
        SubmitReply(accepted=True, id="winch-1"),
        SubmitReply(accepted=False, id=None, errors=[FieldError(path="id", reason="required field is missing")]),
    ]


@pytest.mark.parametrize("msg", _one_of_each(), ids=lambda m: type(m).__name__)
def test_every_message_round_trips_through_json(msg):
    """encode -> decode gives an equal message, and the JSON carries version 1."""
    data = encode(msg)
    assert isinstance(data, bytes)
    assert json.loads(data)["version"] == 1
    assert decode(data, type(msg)) == msg
    assert decode(data.decode(), type(msg)) == msg


def test_round_trip_covers_every_message_type():
    """The round-trip table has at least one message of each top-level type."""
    assert {type(m) for m in _one_of_each()} == set(MESSAGE_TYPES)


def test_empty_mode_command_payload_decodes_to_defaults():
    """A mode command query may carry `{}`: every field has a default."""
    assert decode(b"{}", ModeCommand) == ModeCommand(version=1, reason=None)


# ----------------------------------------------------------------------------- examples


@pytest.mark.parametrize("name", ["winch_contract.json", "box_contract.json", "writing_contract.json", "teleop_contract.json"])
def test_example_contracts_decode_and_validate(name):
    """Each shipped example contract passes decode_contract and validate_contract."""
    c = decode_contract(example_bytes(name))
    assert isinstance(c, Contract)
    assert validate_contract(c) == []
    assert c.specs, "examples should show specs"


def test_winch_example_is_the_crank_task():
    """The winch example: right hand circle about a sideways axle, 4 revolutions, tangent tracked."""
    c = decode_contract(example_bytes("winch_contract.json"))
    m = c.motions.right
    assert c.motions.left is None and isinstance(m, CircleMotion)
    assert m.revolutions == 4.0 and m.axis == (0.0, 1.0, 0.0) and m.frame == "pelvis"
    assert isinstance(c.specs[0].direction, TangentDirection) and c.specs[0].requirement == "tracking"
    assert set(c.specs[0].channels) == {"gain", "reference"}
    assert c.specs[1].force_range == (None, 25.0)
    assert {s.space for s in c.specs[2:]} == {"rotational"}


def test_box_example_squeezes_each_face_inward():
    """The box example bounds each hand's force along its inward face normal to [25, 40] N."""
    c = decode_contract(example_bytes("box_contract.json"))
    squeeze = {s.hand: s for s in c.specs if s.requirement == "constrained"}
    assert isinstance(squeeze["left"].direction, AxisDirection)
    assert squeeze["left"].direction.axis == (0.0, -1.0, 0.0)
    assert squeeze["right"].direction.axis == (0.0, 1.0, 0.0)
    assert squeeze["left"].force_range == squeeze["right"].force_range == (25.0, 40.0)
    assert isinstance(c.motions.left, LineMotion) and isinstance(c.motions.right, LineMotion)


def test_reference_example_decodes_with_normalised_quaternion():
    """The teleop reference decodes; its 4-decimal quaternion comes back with norm 1."""
    r = decode_reference(example_bytes("teleop_reference.json"))
    assert r.hand == "right" and r.frame == "pelvis"
    assert math.isclose(math.sqrt(sum(x * x for x in r.quat_wxyz)), 1.0, abs_tol=1e-12)


# ----------------------------------------------------------------------------- malformed contracts


def _set(path, value):
    """Mutation setting a nested key (path is a tuple of keys/indices) in a contract dict."""

    def mutate(d):
        node = d
        for k in path[:-1]:
            node = node[k]
        node[path[-1]] = value
        return d

    return mutate


def _delete(path):
    def mutate(d):
        node = d
        for k in path[:-1]:
            node = node[k]
        del node[path[-1]]
        return d

    return mutate


def _spec(**fields):
    base = {"hand": "right", "direction": {"kind": "tangent"}, "requirement": "tracking", "channels": ["gain"]}
    base.update(fields)
    return base


def _append_spec(spec):
    def mutate(d):
        d["specs"].append(spec)
        return d

    return mutate


def _many_specs(d):
    d["specs"] = [_spec(name=f"s{i}") for i in range(limits.MAX_SPECS + 1)]
    return d


def _many_waypoints(d):
    d["motions"]["right"]["waypoints"] = [
        {"pos_m": [0.45, -0.1, 0.1 + 0.0001 * i], "time_s": 0.1 * (i + 1)} for i in range(limits.MAX_WAYPOINTS + 1)
    ]
    return d


def _line_too_fast(d):
    d["motions"]["right"] = {"type": "line", "offset_m": [0.0, 0.0, 0.1], "speed_m_s": 3.0}
    return d


def _line_left(d):
    d["motions"]["left"] = {"type": "line", "offset_m": [0.0, 0.0, 0.1], "speed_m_s": 0.1, "duration_s": 1.0}
    return d


# (case id, base contract, mutation, expected path, words the reason must contain)
MALFORMED = [
    ("empty_channels", winch, _set(("specs", 0, "channels"), []), "specs[0].channels", "empty"),
    ("duplicate_channel", winch, _set(("specs", 0, "channels"), ["gain", "reference", "gain"]), "specs[0].channels[2]", "duplicate"),
    ("unknown_channel", winch, _set(("specs", 0, "channels"), ["gain", "stiffness"]), "specs[0].channels[1]", "choices"),
    ("non_unit_axis", winch, _set(("specs", 2, "direction", "axis"), [1.0, 1.0, 0.0]), "specs[2].direction.axis", "1 ± 0.001"),
    ("zero_axis", winch, _set(("specs", 2, "direction", "axis"), [0.0, 0.0, 0.0]), "specs[2].direction.axis", "unit"),
    ("axis_wrong_length", winch, _set(("specs", 2, "direction", "axis"), [1.0, 0.0]), "specs[2].direction.axis", "length 3"),
    ("non_unit_circle_axis", winch, _set(("motions", "right", "axis"), [0.0, 0.95, 0.0]), "motions.right.axis", "0.95"),
    ("negative_rate", winch, _set(("motions", "right", "rate_rad_s"), -1.5), "motions.right.rate_rad_s", "> 0"),
    ("zero_rate", winch, _set(("motions", "right", "rate_rad_s"), 0.0), "motions.right.rate_rad_s", "> 0"),
    ("revolutions_and_angle", winch, _set(("motions", "right", "angle_rad"), 3.0), "motions.right.angle_rad", "exactly one"),
    ("neither_revolutions_nor_angle", winch, _delete(("motions", "right", "revolutions")), "motions.right.revolutions", "exactly one"),
    ("too_many_revolutions", winch, _set(("motions", "right", "revolutions"), 101.0), "motions.right.revolutions", "100"),
    ("zero_radius", winch, _set(("motions", "right", "radius_m"), 0.0), "motions.right.radius_m", "> 0"),
    ("inverted_force_range", box, _set(("specs", 0, "force_range"), [40.0, 25.0]), "specs[0].force_range", "f_min"),
    ("force_bound_too_large", box, _set(("specs", 0, "force_range"), [25.0, 600.0]), "specs[0].force_range[1]", "500"),
    ("torque_bound_too_large", winch, _set(("specs", 2, "force_range"), [None, 80.0]), "specs[2].force_range[1]", "N·m"),
    ("negative_bound_on_subspace", winch, _set(("specs", 1, "force_range"), [-5.0, 25.0]), "specs[1].force_range[0]", "norm"),
    ("constrained_without_bounds", winch, _set(("specs", 1, "force_range"), [None, None]), "specs[1].force_range", "at least one"),
    ("force_range_not_a_pair", winch, _set(("specs", 1, "force_range"), [25.0]), "specs[1].force_range", "length 2"),
    ("spec_for_hand_without_motion", winch, _append_spec(_spec(hand="left")), "specs[5].hand", "no motion"),
    ("too_many_specs", winch, _many_specs, "specs", "at most 32"),
    ("bad_direction_frame", winch, _set(("specs", 2, "direction", "frame"), "base"), "specs[2].direction.frame", "right_palm"),
    ("bad_motion_frame", winch, _set(("motions", "right", "frame"), "map"), "motions.right.frame", "pelvis"),
    ("unknown_direction_kind", winch, _set(("specs", 0, "direction"), {"kind": "radial"}), "specs[0].direction.kind", "tangent_normal"),
    ("missing_direction_kind", winch, _set(("specs", 0, "direction"), {"axis": [1, 0, 0]}), "specs[0].direction.kind", "missing"),
    ("unknown_motion_type", winch, _set(("motions", "right", "type"), "arc"), "motions.right.type", "circle"),
    ("bad_hand", winch, _set(("specs", 0, "hand"), "middle"), "specs[0].hand", "left, right"),
    ("bad_requirement", winch, _set(("specs", 0, "requirement"), "stiff"), "specs[0].requirement", "tracking"),
    ("wrong_type_rate", winch, _set(("motions", "right", "rate_rad_s"), "fast"), "motions.right.rate_rad_s", "float"),
    ("wrong_type_specs", winch, _set(("specs",), {"a": 1}), "specs", "array"),
    ("unknown_top_field", winch, _set(("priority",), 3), "priority", "unknown field"),
    ("unknown_spec_field", winch, _set(("specs", 0, "kp"), 300), "specs[0].kp", "unknown field"),
    ("stiffness_not_positive", winch, _set(("specs", 0, "stiffness"), 0), "specs[0].stiffness", "> 0"),
    ("stiffness_too_large", winch, _set(("specs", 0, "stiffness"), 6000.0), "specs[0].stiffness", "5000"),
    ("rotational_stiffness_too_large", winch, _set(("specs", 2, "stiffness"), 600.0), "specs[2].stiffness", "N·m/rad"),
    ("unknown_direction_field", winch, _set(("specs", 0, "direction", "axis"), [1, 0, 0]), "specs[0].direction.axis", "unknown field"),
    ("id_bad_chars", winch, _set(("id",), "winch 1/2"), "id", "regex"),
    ("id_too_long", winch, _set(("id",), "w" * 65), "id", "64"),
    ("id_missing", winch, _delete(("id",)), "id", "missing"),
    ("description_too_long", winch, _set(("description",), "x" * 2001), "description", "2000"),
    ("no_motion_at_all", winch, _set(("motions",), {"left": None, "right": None}), "motions", "at least one"),
    ("tangent_on_hold", winch, _set(("motions", "right"), {"type": "hold"}), "specs[0].direction.kind", "hold"),
    ("rotational_tangent", winch, _set(("specs", 0, "space"), "rotational"), "specs[0].direction.kind", "rotational"),
    ("timeout_before_duration", winch, _set(("duration_s",), 50.0), "timeout_s", "duration_s"),
    ("duplicate_spec_name", winch, _set(("specs", 1, "name"), "crank_tangent"), "specs[1].name", "duplicate"),
    ("line_speed_and_duration", box, _set(("motions", "left", "speed_m_s"), 0.05), "motions.left.duration_s", "not both"),
    ("line_target_and_offset", box, _set(("motions", "left", "target_pos_m"), [0.3, 0.2, 0.2]), "motions.left.offset_m", "not both"),
    ("line_zero_offset", box, _set(("motions", "left", "offset_m"), [0.0, 0.0, 0.0]), "motions.left.offset_m", "zero"),
    ("line_without_timing", box, _set(("motions", "right", "duration_s"), None), "motions.right.speed_m_s", "exactly one"),
    ("line_too_fast", box, _line_too_fast, "motions.right.speed_m_s", "<= 2.0"),
    ("too_many_waypoints", writing, _many_waypoints, "motions.right.waypoints", "at most 256"),
    ("waypoint_time_not_increasing", writing, _set(("motions", "right", "waypoints", 2, "time_s"), 2.0), "motions.right.waypoints[2].time_s", "greater"),
    ("waypoint_mixed_timing", writing, _set(("motions", "right", "waypoints", 1), {"pos_m": [0.45, -0.1, 0.27], "speed_m_s": 0.1}), "motions.right.waypoints[1].speed_m_s", "same timing"),
    ("waypoint_without_timing", writing, _set(("motions", "right", "waypoints", 1), {"pos_m": [0.45, -0.1, 0.27]}), "motions.right.waypoints[1].time_s", "exactly one"),
    ("waypoints_empty", writing, _set(("motions", "right", "waypoints"), []), "motions.right.waypoints", "empty"),
    ("waypoint_bad_quaternion", writing, _set(("motions", "right", "waypoints", 0, "quat_wxyz"), [0.9, 0.0, 0.0, 0.0]), "motions.right.waypoints[0].quat_wxyz", "quaternion"),
    ("position_out_of_range", writing, _set(("motions", "right", "waypoints", 0, "pos_m"), [45.0, -0.1, 0.15]), "motions.right.waypoints[0].pos_m[0]", "10"),
    ("newer_version", winch, _set(("version",), 2), "version", "newer"),
    ("version_zero", winch, _set(("version",), 0), "version", ">= 1"),
    ("stream_staleness_negative", writing, _set(("motions", "right"), {"type": "stream", "staleness_s": -0.1}), "motions.right.staleness_s", "> 0"),
    ("line_for_left_hand_checked_too", winch, _line_left, "motions.left.duration_s", "not both"),
]


@pytest.mark.parametrize(
    "base, mutate, path, words", [c[1:] for c in MALFORMED], ids=[c[0] for c in MALFORMED]
)
def test_malformed_contract_is_rejected_naming_the_field(base, mutate, path, words):
    """Each malformed contract is rejected with the offending field's path and a reason that says why."""
    data = json.dumps(mutate(base()))
    found = issues_of(data)
    at_path = [reason for p, reason in found if p == path]
    assert at_path, f"expected an issue at {path!r}, got {found}"
    assert any(words in reason for reason in at_path), f"reason at {path!r} should mention {words!r}: {at_path}"


def test_malformed_table_is_large_enough():
    """The brief asks for at least 20 distinct malformed contracts."""
    assert len(MALFORMED) >= 20 and len({c[0] for c in MALFORMED}) == len(MALFORMED)


@pytest.mark.parametrize("literal", ["1e999", "-1e999"])
def test_infinite_number_is_rejected_as_not_finite(literal):
    """A number too large for a double (1e999) is reported as not finite at its field."""
    text = example_bytes("winch_contract.json").decode().replace('"rate_rad_s": 1.2', f'"rate_rad_s": {literal}')
    found = issues_of(text)
    assert ("motions.right.rate_rad_s", f"must be a finite number, got {float(literal)!r}") in found


def test_infinity_in_an_unbounded_position_is_rejected():
    """1e999 in a position coordinate is rejected too, at the coordinate's index."""
    text = example_bytes("winch_contract.json").decode().replace("[0.20, -0.20, 0.12]", "[0.20, 1e999, 0.12]")
    assert "motions.right.centre_m[1]" in paths_of(text)


def test_nan_literal_is_rejected_as_invalid_json():
    """`NaN` is not JSON: the message is rejected, at the field that holds it (issue 15 §4)."""
    text = example_bytes("winch_contract.json").decode().replace('"rate_rad_s": 1.2', '"rate_rad_s": NaN')
    found = issues_of(text)
    assert found[0][0] == "motions.right.rate_rad_s" and "NaN is not valid JSON" in found[0][1]


def test_all_errors_are_collected_not_just_the_first():
    """Type errors in several places and rule violations elsewhere come back in one rejection, in
    field order (the message type's field order, items by index)."""
    d = winch()
    d["id"] = "bad id"
    d["specs"][0]["channels"] = []
    d["specs"][1]["hand"] = "middle"
    d["motions"]["right"]["angle_rad"] = 3.0  # rule: revolutions and angle_rad both given
    d["specs"][2]["direction"]["axis"] = [0.0, 2.0, 0.0]  # out of the component bound: the unit-norm rule says why
    d["specs"][3]["force_range"] = [1.0, 0.5]  # rule: f_min > f_max
    d["specs"].append(_spec(hand="left"))  # rule: no left motion
    assert paths_of(json.dumps(d)) == [
        "id",
        "motions.right.angle_rad",
        "specs[0].channels",
        "specs[1].hand",
        "specs[2].direction.axis",
        "specs[3].force_range",
        "specs[5].hand",
    ]


def test_validation_error_message_names_path_and_reason():
    """str(ValidationError) reads `path: reason; ...` and the error is a KpidError."""
    d = winch()
    d["specs"][0]["channels"] = []
    with pytest.raises(KpidError) as info:
        decode_contract(json.dumps(d))
    assert "specs[0].channels: must not be empty" in str(info.value)


def test_not_an_object_and_not_json_are_rejected_at_root():
    """A JSON array, or text that is not JSON, is rejected with the root path `$`."""
    assert paths_of(b"[1, 2]") == ["$"]
    assert paths_of(b"{not json") == ["$"]


def test_oversized_message_is_rejected_without_parsing():
    """A contract larger than MAX_MESSAGE_BYTES is rejected at `$` with the size."""
    blob = b" " * (limits.MAX_MESSAGE_BYTES + 1)
    found = issues_of(blob)
    assert found[0][0] == "$" and "too large" in found[0][1]


# ----------------------------------------------------------------------------- normalisation


def test_unit_vectors_within_tolerance_are_normalised():
    """An axis or quaternion off unit length by < 1e-3 is accepted and comes back with norm 1."""
    d = winch()
    d["motions"]["right"]["axis"] = [0.0, 1.0009, 0.0]
    d["specs"][2]["direction"]["axis"] = [0.7071, 0.0, 0.7071]
    c = decode_contract(json.dumps(d))
    assert c.motions.right.axis == (0.0, 1.0, 0.0)
    ax = c.specs[2].direction.axis
    assert math.isclose(math.hypot(*ax), 1.0, abs_tol=1e-12)


def test_unit_vector_just_outside_tolerance_is_rejected_with_a_suggestion():
    """|n| = 1.002 is rejected; the reason gives the tolerance and the normalised vector."""
    d = winch()
    d["motions"]["right"]["axis"] = [0.0, 0.998, 0.0]
    (reason,) = [r for p, r in issues_of(json.dumps(d)) if p == "motions.right.axis"]
    assert "1 ± 0.001" in reason and "[0.0000, 1.0000, 0.0000]" in reason


# ----------------------------------------------------------------------------- Python-built contracts


def _python_contract(**overrides) -> Contract:
    fields = dict(
        id="py-1",
        motions=HandMotions(
            right=CircleMotion(centre_m=(0.35, -0.2, 0.05), axis=(0.0, 1.0, 0.0), revolutions=2.0, rate_rad_s=1.0)
        ),
        specs=[Spec(hand="right", direction=TangentDirection(), requirement="tracking", channels=["gain"])],
    )
    fields.update(overrides)
    return Contract(**fields)


def test_validate_contract_accepts_a_python_built_contract():
    """A Contract built in Python validates with no errors."""
    assert validate_contract(_python_contract()) == []


def test_validate_contract_checks_bounds_that_construction_skips():
    """Structs do not check bounds when built in Python; validate_contract does (NaN, empty list)."""
    c = _python_contract(
        motions=HandMotions(
            right=CircleMotion(centre_m=(0.35, float("nan"), 0.05), axis=(0.0, 1.0, 0.0), revolutions=2.0, rate_rad_s=1.0)
        ),
        specs=[Spec(hand="right", direction=TangentDirection(), requirement="tracking", channels=[])],
    )
    errors = validate_contract(c)
    assert all(isinstance(e, FieldError) for e in errors)
    paths = {e.path for e in errors}
    assert {"motions.right.centre_m[1]", "specs[0].channels"} <= paths


def test_validate_contract_does_not_modify_its_argument():
    """validate_contract only reports; check_contract returns a normalised copy."""
    c = _python_contract(
        motions=HandMotions(
            right=CircleMotion(centre_m=(0.35, -0.2, 0.05), axis=(0.0, 1.0005, 0.0), revolutions=2.0, rate_rad_s=1.0)
        )
    )
    assert validate_contract(c) == []
    assert c.motions.right.axis == (0.0, 1.0005, 0.0)
    fixed = check_contract(c)
    assert fixed.motions.right.axis == (0.0, 1.0, 0.0) and fixed is not c


def test_check_contract_raises_with_every_problem():
    """check_contract raises ValidationError for an invalid Python-built contract."""
    c = _python_contract(specs=[Spec(hand="left", direction=TangentDirection(), requirement="tracking", channels=["gain"])])
    with pytest.raises(ValidationError) as info:
        check_contract(c)
    assert [p for p, _ in info.value.issues] == ["specs[0].hand"]


def test_validate_contract_accepts_numpy_arrays_and_dicts():
    """Vectors given as numpy arrays are checked like tuples; a plain dict validates like JSON."""
    c = _python_contract(
        motions=HandMotions(
            right=CircleMotion(centre_m=np.array([0.35, -0.2, 0.05]), axis=np.array([0.0, 1.0, 0.0]), revolutions=2.0, rate_rad_s=1.0)
        )
    )
    assert validate_contract(c) == []
    d = winch()
    assert validate_contract(d) == []
    d["specs"][0]["channels"] = ["gain", "gain"]
    assert [e.path for e in validate_contract(d)] == ["specs[0].channels[1]"]


# ----------------------------------------------------------------------------- submit replies


def test_accept_contract_accepts_a_valid_contract():
    """accept_contract returns the contract and an accepting reply with its id."""
    c, reply = accept_contract(example_bytes("winch_contract.json"))
    assert c is not None and reply == SubmitReply(accepted=True, id="winch-1", errors=[])


def test_accept_contract_rejects_with_the_id_and_every_error():
    """A rejected submission still names the contract's id and lists each problem as a FieldError."""
    d = winch()
    d["specs"][0]["channels"] = []
    d["specs"][1]["force_range"] = [30.0, 20.0]
    c, reply = accept_contract(json.dumps(d))
    assert c is None and not reply.accepted and reply.id == "winch-1"
    assert [e.path for e in reply.errors] == ["specs[0].channels", "specs[1].force_range"]
    assert decode(encode(reply), SubmitReply) == reply


def test_accept_contract_on_garbage_has_no_id():
    """Bytes that are not JSON give a rejection without an id."""
    c, reply = accept_contract(b"\xff\xfe")
    assert c is None and reply.id is None and reply.errors[0].path == "$"


# ----------------------------------------------------------------------------- references


def _reference_dict(**overrides) -> dict:
    d = json.loads(example_bytes("teleop_reference.json"))
    d.update(overrides)
    return d


@pytest.mark.parametrize(
    "overrides, path",
    [
        ({"quat_wxyz": [0.5, 0.0, 0.0, 0.0]}, "quat_wxyz"),
        ({"frame": "right_palm"}, "frame"),
        ({"hand": "both"}, "hand"),
        ({"seq": -1}, "seq"),
        ({"t_ns": -5}, "t_ns"),
        ({"pos_m": [0.3, 0.2]}, "pos_m"),
        ({"twist": [0.0, 0.0, 0.0, 0.0, 0.0, 100.0]}, "twist[5]"),
        ({"speed": 1.0}, "speed"),
    ],
)
def test_malformed_reference_is_rejected_naming_the_field(overrides, path):
    """decode_reference rejects a bad streamed target with the field's path."""
    with pytest.raises(ValidationError) as info:
        decode_reference(json.dumps(_reference_dict(**overrides)))
    assert path in [p for p, _ in info.value.issues], info.value.issues


def test_reference_missing_seq_is_rejected():
    """seq is required: without it kpid cannot order targets."""
    d = _reference_dict()
    del d["seq"]
    with pytest.raises(ValidationError) as info:
        decode_reference(json.dumps(d))
    assert info.value.issues == [("seq", "required field is missing")]


def test_validate_reference_on_python_object():
    """validate_reference reports a non-unit quaternion of a Python-built Reference."""
    good = Reference(hand="left", seq=0, pos_m=(0.3, 0.2, 0.1), quat_wxyz=(1.0, 0.0, 0.0, 0.0))
    assert validate_reference(good) == []
    bad = Reference(hand="left", seq=0, pos_m=(0.3, 0.2, 0.1), quat_wxyz=(0.0, 0.0, 0.0, 0.0))
    assert [e.path for e in validate_reference(bad)] == ["quat_wxyz"]


# ----------------------------------------------------------------------------- keys


def test_keys_for_robot():
    """Every key expression lives under kpi/<robot>."""
    k = Keys.for_robot("g1")
    assert k.prefix == "kpi/g1"
    assert k.contract == "kpi/g1/contract"
    assert k.contract_submit == "kpi/g1/contract/submit"
    assert (k.reference_left, k.reference_right) == ("kpi/g1/reference/left", "kpi/g1/reference/right")
    assert k.reference("right") == k.reference_right
    assert (k.state, k.events, k.status, k.alive) == ("kpi/g1/state", "kpi/g1/events", "kpi/g1/status", "kpi/g1/alive")
    assert [k.mode(c) for c in ("enable", "hold", "stop", "reset")] == [
        k.mode_enable, k.mode_hold, k.mode_stop, k.mode_reset
    ] == ["kpi/g1/mode/enable", "kpi/g1/mode/hold", "kpi/g1/mode/stop", "kpi/g1/mode/reset"]
    assert k.mode_any == "kpi/g1/mode/*" and k.reference_any == "kpi/g1/reference/*"


def test_keys_parse_their_own_keys():
    """Reference and mode keys parse back to the hand / command; foreign keys give None."""
    k = Keys.for_robot("g1")
    assert k.parse_reference_hand("kpi/g1/reference/left") == "left"
    assert k.parse_reference_hand("kpi/g2/reference/left") is None
    assert k.parse_reference_hand("kpi/g1/reference/both") is None
    assert k.parse_mode_command("kpi/g1/mode/stop") == "stop"
    assert k.parse_mode_command("kpi/g1/mode/fly") is None


@pytest.mark.parametrize("robot", ["", "G1", "g1/x", "g 1", "g1*", "a" * 65, "kpi/**", "ü"])
def test_bad_robot_names_are_rejected(robot):
    """Robot names are [a-z0-9_-]+ (at most 64): anything else would break or widen key expressions."""
    with pytest.raises(ValidationError) as info:
        Keys.for_robot(robot)
    assert info.value.issues[0][0] == "robot"


def test_good_robot_names_are_accepted():
    """Lower-case letters, digits, _ and - make a robot name."""
    for robot in ("g1", "g1_lab-2", "0"):
        assert check_robot_name(robot) == robot


def test_bad_hand_and_command_are_rejected():
    """reference() and mode() accept only known hands and commands."""
    k = Keys.for_robot("g1")
    with pytest.raises(ValidationError):
        k.reference("both")
    with pytest.raises(ValidationError):
        k.mode("jump")


# ----------------------------------------------------------------------------- structs


def test_structs_are_keyword_only_and_reject_unknown_fields():
    """Every wire struct is kw_only and forbids unknown fields (so typos are errors, not ignored)."""
    import msgspec

    import kpid.wire as w

    structs = [getattr(w, n) for n in w.__all__ if isinstance(getattr(w, n), type) and issubclass(getattr(w, n), msgspec.Struct)]
    assert len(structs) > 20
    for cls in structs:
        assert cls.__struct_config__.forbid_unknown_fields, cls
        fields = msgspec.structs.fields(cls)
        if fields:
            with pytest.raises(TypeError):
                cls(*[object()] * len(fields))  # positional arguments are refused


def test_copy_of_decoded_contract_is_independent():
    """Decoded contracts are ordinary mutable structs; deep copies compare equal."""
    c = decode_contract(example_bytes("box_contract.json"))
    assert copy.deepcopy(c) == c


def test_check_contract_and_encode_accept_numpy_fields():
    """check_contract and encode turn numpy arrays into JSON lists (e.g. a stiffness from K.ravel())."""
    c = _python_contract(
        motions=HandMotions(
            right=CircleMotion(centre_m=np.array([0.35, -0.2, 0.05]), axis=np.array([0.0, 1.0, 0.0]), revolutions=2.0, rate_rad_s=np.float64(1.0))
        )
    )
    assert check_contract(c).motions.right.centre_m == (0.35, -0.2, 0.05)
    hs = _hand_state(0.3)
    hs.stiffness = np.eye(6).ravel() * 300.0
    assert decode(encode(hs), HandState).stiffness[7] == 300.0


def test_check_contract_reports_unencodable_objects():
    """An object that cannot be encoded is reported at `$`, not as a raw TypeError."""
    c = _python_contract(id=object())
    with pytest.raises(ValidationError) as info:
        check_contract(c)
    assert info.value.issues[0][0] == "$"


def test_a_flood_of_errors_is_capped_and_counted():
    """Hundreds of bad waypoints give at most MAX_ISSUES problems plus a line counting the rest."""
    d = writing()
    d["motions"]["right"]["waypoints"] = [{"pos_m": [0.45, -0.1, 0.2], "time_s": -1.0} for _ in range(200)]
    found = issues_of(json.dumps(d))
    assert len(found) == limits.MAX_ISSUES + 1
    assert found[-1] == ("$", f"{200 - limits.MAX_ISSUES} more problems not listed")


def test_an_oversized_list_is_reported_once_not_per_item():
    """A list over its bound is reported by its length; its items are not each re-checked."""
    d = writing()
    d["motions"]["right"]["waypoints"] = [{"pos_m": [0.45, -0.1, 0.2], "time_s": -1.0}] * 300
    assert issues_of(json.dumps(d)) == [("motions.right.waypoints", "at most 256 items allowed, got 300")]


@pytest.mark.parametrize("tag", [["line"], {"type": "line"}, 3.5, True, None])
def test_a_non_string_motion_type_is_a_rejection_naming_the_tag_field(tag):
    """A list, object or number where a tagged union's tag belongs is rejected at that field, never a crash."""
    import json

    doc = json.loads(example_bytes("winch_contract.json"))
    doc["motions"]["right"]["type"] = tag
    found = issues_of(json.dumps(doc))
    assert any(path == "motions.right.type" for path, _ in found), found
