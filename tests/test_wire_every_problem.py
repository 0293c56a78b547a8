"""A rejection lists every problem of a message at once — type and rule — in field order, and a
type error in one place never hides a rule broken in another (issue 12, section 4)."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest

from kpid.errors import ValidationError
from kpid.wire import (
    decode_contract,
    decode_reference,
    validate_contract,
    validate_reference,
)
from kpid.wire.contract import Contract
from kpid.wire.order import path_key

EXAMPLES = Path(__file__).resolve().parents[1] / "schemas" / "examples"


def _winch() -> dict:
    return json.loads((EXAMPLES / "winch_contract.json").read_text())


def _issues(d: dict) -> list[tuple[str, str]]:
    with pytest.raises(ValidationError) as info:
        decode_contract(json.dumps(d))
    return list(info.value.issues)


def _axis_spec(**kw) -> dict:
    spec = {"hand": "right", "direction": {"kind": "axis", "axis": [1.0, 0.0, 0.0], "frame": "pelvis"},
            "requirement": "compliant", "channels": ["gain"]}
    spec.update(kw)
    return spec


def test_a_type_error_does_not_hide_the_rules_of_the_rest_of_the_contract():
    """A wrong-typed id used to hide every rule: the non-unit axis, the inverted force range and the
    spec for a hand without a motion only appeared once the types were fixed. Now all four come
    back in one reply, in field order."""
    d = _winch()
    d["id"] = 42
    d["specs"] = [
        _axis_spec(direction={"kind": "axis", "axis": [0.6, 0.6, 0.0], "frame": "pelvis"}),
        _axis_spec(requirement="constrained", force_range=[30.0, 10.0]),
        _axis_spec(hand="left"),
    ]
    assert [p for p, _ in _issues(d)] == ["id", "specs[0].direction.axis", "specs[1].force_range", "specs[2].hand"]


def test_a_bad_frame_does_not_hide_a_non_unit_axis_in_the_same_spec():
    d = _winch()
    d["specs"] = [_axis_spec(direction={"kind": "axis", "axis": [0.5, 0.5, 0.0], "frame": "elbow"})]
    found = _issues(d)
    assert [p for p, _ in found] == ["specs[0].direction.axis", "specs[0].direction.frame"]
    assert "unit vector" in found[0][1] and "'elbow'" in found[1][1]


def test_a_bad_requirement_does_not_hide_the_specs_other_rules():
    """Within one spec: an unknown requirement, a duplicate channel and an inverted band, all listed."""
    d = _winch()
    d["specs"] = [_axis_spec(requirement="trackin", channels=["gain", "gain"], force_range=[5.0, 1.0])]
    assert [p for p, _ in _issues(d)] == ["specs[0].requirement", "specs[0].force_range", "specs[0].channels[1]"]


def test_an_out_of_bound_component_gets_the_unit_vector_message_not_the_bound():
    """`axis [0, 0, 1.2]` broke the component bound (±1.001) first and said ``Expected `float` <= 1.001``."""
    d = _winch()
    d["specs"][2]["direction"]["axis"] = [0.0, 0.0, 1.2]
    d["motions"]["right"]["axis"] = [0.0, 3.0, 0.0]
    found = dict(_issues(d))
    assert set(found) == {"motions.right.axis", "specs[2].direction.axis"}
    assert found["specs[2].direction.axis"].startswith("must be a unit vector: its norm is 1.2, allowed 1 ± 0.001")
    assert "[0.0000, 0.0000, 1.0000]" in found["specs[2].direction.axis"]
    assert not any("Expected" in r for r in found.values())


def test_a_component_that_is_not_a_number_is_still_named_by_its_index():
    d = _winch()
    d["specs"][2]["direction"]["axis"] = [0.0, "x", 1.0]
    (found,) = _issues(d)
    assert found[0] == "specs[2].direction.axis[1]" and "got 'x'" in found[1]


def test_a_type_error_says_got_once_with_the_value():
    """``id: Expected `str`, got `int`, got 42`` doubled "got"."""
    d = _winch()
    d["id"] = 42
    d["timeout_s"] = "soon"
    found = dict(_issues(d))
    assert found["id"] == "Expected `str`, got 42 (`int`)"
    assert found["timeout_s"].count("got") == 1 and "'soon'" in found["timeout_s"]


def test_problems_come_in_field_order_whatever_was_checked_first():
    """A rule on a late field (timeout_s), type errors in the middle (specs) and on the first field
    (version) are listed in the Contract's field order."""
    d = _winch()
    d["version"] = "one"
    d["duration_s"] = 90.0  # timeout_s (60) < duration_s: a rule at timeout_s
    d["specs"][1]["hand"] = "middle"
    d["motions"]["right"]["revolutions"] = -1
    paths = [p for p, _ in _issues(d)]
    assert paths == ["version", "motions.right.revolutions", "specs[1].hand", "timeout_s"]
    fields = [f for f in Contract.__struct_fields__]
    assert fields.index("version") < fields.index("motions") < fields.index("specs") < fields.index("timeout_s")


def test_field_order_puts_items_by_index_and_struct_fields_by_declaration():
    raw = _winch()
    keys = [path_key(p, raw, Contract) for p in ("$", "id", "specs[2].name", "specs[2].hand",
                                                  "specs[2].direction.axis", "specs[2].direction.frame",
                                                  "specs[10].hand")]
    assert keys == sorted(keys)


def test_validate_contract_lists_the_same_problems_as_the_decoder():
    d = _winch()
    d["id"] = 42
    d["specs"][2]["direction"] = {"kind": "axis", "axis": [0.5, 0.5, 0.0], "frame": "elbow"}
    d["specs"].append(_axis_spec(hand="left"))
    via_python = [(e.path, e.reason) for e in validate_contract(copy.deepcopy(d))]
    assert via_python == _issues(d)
    assert len(via_python) == 4


def test_waypoints_rules_run_beside_a_waypoint_with_a_type_error():
    d = json.loads((EXAMPLES / "writing_contract.json").read_text())
    wps = d["motions"]["right"]["waypoints"]
    wps[0]["pos_m"] = [0.4, "y", 0.1]
    wps[2]["time_s"] = wps[1]["time_s"]  # not increasing
    paths = [p for p, _ in _issues(d)]
    assert paths == ["motions.right.waypoints[0].pos_m[1]", "motions.right.waypoints[2].time_s"]


def test_a_reference_lists_its_bad_hand_and_its_non_unit_quaternion_together():
    r = json.loads((EXAMPLES / "teleop_reference.json").read_text())
    r["hand"] = "middle"
    r["quat_wxyz"] = [0.0, 0.0, 1.2, 0.0]
    with pytest.raises(ValidationError) as info:
        decode_reference(json.dumps(r))
    found = list(info.value.issues)
    assert [p for p, _ in found] == ["hand", "quat_wxyz"]
    assert found[1][1].startswith("must be a unit quaternion: its norm is 1.2")
    assert [(e.path, e.reason) for e in validate_reference(r)] == found


def test_an_oversized_spec_list_is_one_problem_not_one_per_spec():
    """Over MAX_SPECS the list is reported once; its items are not checked (type or rule), however
    many they are."""
    from kpid.wire import limits

    d = _winch()
    d["specs"] = [_axis_spec(hand="left", name=f"s{i}") for i in range(limits.MAX_SPECS + 1)]
    assert [p for p, _ in _issues(d)] == ["specs"]
    d["specs"] = d["specs"][: limits.MAX_SPECS]
    assert [p for p, _ in _issues(d)] == [f"specs[{i}].hand" for i in range(limits.MAX_SPECS)]
