"""kpid.wire JSON Schemas: checked-in files match the code, examples validate, descriptions are complete."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import jsonschema
import pytest

from kpid.errors import ValidationError
from kpid.wire import decode, decode_contract, decode_reference
from kpid.wire.codec import MESSAGE_TYPES
from kpid.wire.schema import SCHEMAS, generate_schemas, render, stale_schemas, write_schemas

REPO = Path(__file__).resolve().parents[1]
SCHEMA_DIR = REPO / "schemas"
EXAMPLES = SCHEMA_DIR / "examples"

# example file -> schema file it must satisfy
EXAMPLE_SCHEMA = {
    "winch_contract.json": "contract.schema.json",
    "box_contract.json": "contract.schema.json",
    "writing_contract.json": "contract.schema.json",
    "teleop_contract.json": "contract.schema.json",
    "teleop_reference.json": "reference.schema.json",
    "interaction_state.json": "interaction_state.schema.json",
    "event.json": "event.schema.json",
    "warning_event.json": "event.schema.json",
    "status.json": "status.schema.json",
    "mode_command.json": "mode_command.schema.json",
    "mode_reply.json": "mode_reply.schema.json",
    "submit_reply_rejected.json": "submit_reply.schema.json",
}

GENERATED = generate_schemas()


def test_checked_in_schemas_match_the_code():
    """schemas/*.schema.json equal freshly generated schemas (else: run tools/gen_schemas.py)."""
    stale = stale_schemas(SCHEMA_DIR)
    assert not stale, f"stale JSON Schemas {stale}: run `python tools/gen_schemas.py` and commit schemas/"


def test_one_schema_per_top_level_message():
    """Every top-level message type has exactly one schema file, and the file names are as documented."""
    assert {t for t, _ in SCHEMAS.values()} == set(MESSAGE_TYPES)
    assert set(GENERATED) == {
        "contract.schema.json",
        "reference.schema.json",
        "interaction_state.schema.json",
        "event.schema.json",
        "status.schema.json",
        "mode_command.schema.json",
        "mode_reply.schema.json",
        "submit_reply.schema.json",
    }


@pytest.mark.parametrize("name", sorted(GENERATED))
def test_schema_is_valid_draft_2020_12_with_id_title_and_description(name):
    """Each schema is a valid 2020-12 schema with $id, a title and a top-level description."""
    schema = GENERATED[name]
    jsonschema.Draft202012Validator.check_schema(schema)
    assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    assert schema["$id"].startswith("urn:kpid:schema:")
    assert schema["title"].startswith("kpid ")
    assert "kpi/<robot>" in schema["description"] and "version 1" in schema["description"]
    assert schema["additionalProperties"] is False


@pytest.mark.parametrize("name", sorted(GENERATED))
def test_every_struct_and_field_has_a_description(name):
    """Every object and every property in every schema explains itself (people and LLMs write from it)."""
    schema = GENERATED[name]
    objects = {"<root>": schema, **schema.get("$defs", {})}
    missing = [
        f"{obj}.{prop}"
        for obj, d in objects.items()
        for prop, spec in d.get("properties", {}).items()
        if not spec.get("description")
    ]
    missing += [obj for obj, d in objects.items() if d.get("type") == "object" and not d.get("description")]
    assert not missing, f"no description: {missing}"


def test_generation_is_deterministic_and_rendered_canonically():
    """Two generations are equal; rendered text has sorted keys, indent 2 and a trailing newline."""
    assert generate_schemas() == GENERATED
    text = render(GENERATED["contract.schema.json"])
    assert text.endswith("}\n") and text.startswith('{\n  "$defs"')
    assert text == json.dumps(json.loads(text), indent=2, sort_keys=True, ensure_ascii=False) + "\n"


def test_stale_check_reports_missing_and_changed_files(tmp_path):
    """stale_schemas lists files that differ or are missing; write_schemas fixes them."""
    write_schemas(tmp_path)
    assert stale_schemas(tmp_path) == []
    (tmp_path / "event.schema.json").write_text("{}\n", encoding="utf-8")
    (tmp_path / "status.schema.json").unlink()
    assert stale_schemas(tmp_path) == ["event.schema.json", "status.schema.json"]
    assert write_schemas(tmp_path) == ["event.schema.json", "status.schema.json"]
    assert stale_schemas(tmp_path) == []


def test_gen_schemas_tool_check_exits_1_listing_stale_files(tmp_path):
    """`tools/gen_schemas.py --check` exits 1 naming the stale file and how to fix it; 0 when current."""
    tool = [sys.executable, str(REPO / "tools" / "gen_schemas.py")]
    subprocess.run([*tool, "--out", str(tmp_path)], check=True, capture_output=True)
    ok = subprocess.run([*tool, "--check", "--out", str(tmp_path)], capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
    (tmp_path / "mode_reply.schema.json").write_text("{}\n", encoding="utf-8")
    bad = subprocess.run([*tool, "--check", "--out", str(tmp_path)], capture_output=True, text=True)
    assert bad.returncode == 1
    assert "mode_reply.schema.json" in bad.stderr and "tools/gen_schemas.py" in bad.stderr


def test_every_example_file_is_listed():
    """Each file in schemas/examples/ is covered by the example tests below."""
    assert {p.name for p in EXAMPLES.glob("*.json")} == set(EXAMPLE_SCHEMA)


@pytest.mark.parametrize("example", sorted(EXAMPLE_SCHEMA))
def test_example_validates_against_its_json_schema(example):
    """Each example message satisfies its published JSON Schema file under a strict 2020-12
    validator (formats checked; what a client in another language would check)."""
    schema = json.loads((SCHEMA_DIR / EXAMPLE_SCHEMA[example]).read_text(encoding="utf-8"))
    assert not unknown_keywords(schema)
    instance = json.loads((EXAMPLES / example).read_text(encoding="utf-8"))
    validator = jsonschema.Draft202012Validator(schema, format_checker=jsonschema.Draft202012Validator.FORMAT_CHECKER)
    errors = [e.message for e in validator.iter_errors(instance)]
    assert not errors, errors


# ----------------------------------------------------------------------------- strict 2020-12


def _standard_keywords() -> frozenset[str]:
    """Every keyword of the JSON Schema 2020-12 vocabularies, read from their meta-schemas."""
    from jsonschema_specifications import REGISTRY

    vocabularies = ("core", "applicator", "unevaluated", "validation", "meta-data", "format-annotation", "content")
    out: set[str] = set()
    for v in vocabularies:
        out |= set(REGISTRY.contents(f"https://json-schema.org/draft/2020-12/meta/{v}")["properties"])
    return frozenset(out)


STANDARD = _standard_keywords()
_SUB_MAPS = ("properties", "patternProperties", "$defs", "dependentSchemas")
_SUB_ONE = ("items", "additionalProperties", "not", "if", "then", "else", "contains", "propertyNames",
            "unevaluatedItems", "unevaluatedProperties", "contentSchema")
_SUB_LISTS = ("allOf", "anyOf", "oneOf", "prefixItems")


def unknown_keywords(schema, where: str = "#") -> list[str]:
    """Where a schema uses a keyword that is not JSON Schema 2020-12 (what strict validators such
    as Ajv's strict mode reject: `unknown keyword`)."""
    if not isinstance(schema, dict):
        return []
    out = [f"{where}/{k}" for k in schema if k not in STANDARD]
    for k in _SUB_MAPS:
        for name, sub in (schema.get(k) or {}).items():
            out += unknown_keywords(sub, f"{where}/{k}/{name}")
    for k in _SUB_ONE:
        if k in schema:
            out += unknown_keywords(schema[k], f"{where}/{k}")
    for k in _SUB_LISTS:
        for i, sub in enumerate(schema.get(k) or ()):
            out += unknown_keywords(sub, f"{where}/{k}/{i}")
    return out


def test_the_keyword_check_finds_a_non_standard_keyword():
    """The check below is not vacuous: msgspec's own union schema uses OpenAPI's `discriminator`."""
    import msgspec

    from kpid.wire.directions import Direction

    raw = msgspec.json.schema(Direction)
    assert any(w.endswith("/discriminator") for w in unknown_keywords(raw))
    assert "anyOf" in STANDARD and "prefixItems" in STANDARD and "discriminator" not in STANDARD


@pytest.mark.parametrize("name", sorted(GENERATED))
def test_published_schemas_use_only_standard_2020_12_keywords(name):
    """Every published schema (the file in schemas/ and the generated one) is valid against the
    2020-12 meta-schema and uses no keyword outside its vocabularies (no `discriminator`)."""
    published = json.loads((SCHEMA_DIR / name).read_text(encoding="utf-8"))
    for schema in (published, GENERATED[name]):
        jsonschema.Draft202012Validator.check_schema(schema)
        assert not unknown_keywords(schema), unknown_keywords(schema)


def test_the_logs_channel_schemas_use_only_standard_keywords():
    """The JSON Schemas written into every MCAP log (Foxglove reads them) are strict 2020-12 too."""
    from kpid.log import default_registry

    for spec in default_registry():
        jsonschema.Draft202012Validator.check_schema(spec.schema)
        assert not unknown_keywords(spec.schema), (spec.topic, unknown_keywords(spec.schema))


def test_tagged_unions_still_select_their_variant_by_the_tag():
    """Without `discriminator`, `anyOf` of the variants (each tag an enum of one value) still
    accepts each variant and rejects an unknown tag, and the union's description names the tag."""
    schema = GENERATED["contract.schema.json"]
    validator = jsonschema.Draft202012Validator(schema)
    d = _winch()
    assert not list(validator.iter_errors(d))
    d["specs"][0]["direction"] = {"kind": "axis", "axis": [1.0, 0.0, 0.0], "frame": "pelvis"}
    assert not list(validator.iter_errors(d))
    d["specs"][0]["direction"] = {"kind": "radial"}
    assert list(validator.iter_errors(d))
    left = schema["$defs"]["HandMotions"]["properties"]["left"]["anyOf"][0]
    assert "`type` field selects the variant" in left["description"] and "`waypoints`" in left["description"]


@pytest.mark.parametrize("example", sorted(EXAMPLE_SCHEMA))
def test_example_decodes_with_kpid(example):
    """Each example decodes into its message type (contracts and references with full validation)."""
    data = (EXAMPLES / example).read_bytes()
    schema_name = EXAMPLE_SCHEMA[example]
    if schema_name == "contract.schema.json":
        decode_contract(data)
    elif schema_name == "reference.schema.json":
        decode_reference(data)
    else:
        type_ = SCHEMAS[schema_name][0]
        assert isinstance(decode(data, type_), type_)


def _winch() -> dict:
    return json.loads((EXAMPLES / "winch_contract.json").read_text(encoding="utf-8"))


def _with(path, value):
    d = _winch()
    node = d
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    return d


@pytest.mark.parametrize(
    "instance",
    [
        _with(("specs", 0, "channels"), []),
        _with(("specs", 0, "channels"), ["gain", "gain"]),
        _with(("specs", 0, "direction"), {"kind": "radial"}),
        _with(("motions", "right", "type"), "arc"),
        _with(("motions", "right", "rate_rad_s"), -1.0),
        _with(("specs", 2, "direction", "frame"), "base"),
        _with(("id",), "has space"),
        _with(("priority",), 1),
        _with(("specs", 1, "force_range"), [None, 900.0]),
    ],
    ids=["empty_channels", "dup_channels", "bad_kind", "bad_type", "neg_rate", "bad_frame", "bad_id", "unknown", "big_force"],
)
def test_schema_and_kpid_agree_on_type_level_rejections(instance):
    """Type-level mistakes are caught by the JSON Schema as well as by kpid's decoder."""
    validator = jsonschema.Draft202012Validator(GENERATED["contract.schema.json"])
    assert list(validator.iter_errors(instance)), "the schema should reject this"
    with pytest.raises(ValidationError):
        decode_contract(json.dumps(instance))


def test_tagged_unions_are_explained_in_the_schema():
    """Direction and motion variants appear as named $defs with a `kind`/`type` discriminator."""
    defs = GENERATED["contract.schema.json"]["$defs"]
    for name in ("TangentDirection", "TangentNormalDirection", "PlaneTangentDirection", "PlaneNormalDirection", "AxisDirection"):
        assert defs[name]["properties"]["kind"]["enum"] and "kind" in defs[name]["required"]
    for name in ("HoldMotion", "LineMotion", "CircleMotion", "WaypointsMotion", "StreamMotion"):
        assert defs[name]["properties"]["type"]["enum"] and "type" in defs[name]["required"]
    assert defs["Spec"]["properties"]["channels"]["uniqueItems"] is True
