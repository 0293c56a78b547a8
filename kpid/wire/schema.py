"""JSON Schemas of the top-level wire messages, generated from the msgspec Structs.

``generate_schemas()`` returns one schema per message, keyed by file name; ``tools/gen_schemas.py``
writes them to ``schemas/`` and CI checks that the files there match the code.

The schemas use JSON Schema 2020-12 keywords only, so strict validators accept them: msgspec
marks a tagged union with OpenAPI's ``discriminator``, which :func:`standard_keywords_only`
replaces by a sentence in the union's description (each variant's tag is already an ``enum``
of one value, so ``anyOf`` alone selects the variant).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import msgspec

from kpid.wire import limits as L
from kpid.wire.contract import Contract
from kpid.wire.events import Event
from kpid.wire.mode import ModeCommand, ModeReply
from kpid.wire.reference import Reference
from kpid.wire.reply import SubmitReply
from kpid.wire.state import InteractionState
from kpid.wire.status import Status

DIALECT = "https://json-schema.org/draft/2020-12/schema"

_COMMON = (
    f"kpid wire message, version {L.WIRE_VERSION}. JSON; SI units with the unit in the field name "
    "(_m, _s, _m_s, _rad_s, _ns, _us, _hz); quaternions are (w, x, y, z); forces are robot-on-environment. "
    "Unknown fields are rejected."
)

SCHEMAS: dict[str, tuple[type, str]] = {
    "contract.schema.json": (
        Contract,
        "Put on `kpi/<robot>/contract`, or send as the payload of a query on `kpi/<robot>/contract/submit` "
        "to get a SubmitReply (accepted, or every problem with its field path).",
    ),
    "reference.schema.json": (
        Reference,
        "Put on `kpi/<robot>/reference/<left|right>` while that hand runs a `stream` motion.",
    ),
    "interaction_state.schema.json": (InteractionState, "Published by kpid at 100 Hz on `kpi/<robot>/state`."),
    "event.schema.json": (Event, "Published by kpid on `kpi/<robot>/events`."),
    "status.schema.json": (Status, "Reply of the queryable `kpi/<robot>/status`."),
    "mode_command.schema.json": (
        ModeCommand,
        "Payload (optional) of a query on `kpi/<robot>/mode/<enable|hold|stop|reset>`.",
    ),
    "mode_reply.schema.json": (
        ModeReply,
        "Reply of a query on `kpi/<robot>/mode/<enable|hold|stop|reset>`.",
    ),
    "submit_reply.schema.json": (SubmitReply, "Reply of the queryable `kpi/<robot>/contract/submit`."),
}
"""File name -> (message type, where it travels)."""


def standard_keywords_only(node: Any) -> Any:
    """``node`` (a schema, changed in place) without the non-standard ``discriminator`` keyword:
    each union that had one says in its description which field selects the variant."""
    if isinstance(node, dict):
        disc = node.get("discriminator")
        if isinstance(disc, dict) and ("anyOf" in node or "oneOf" in node):
            del node["discriminator"]
            field = disc.get("propertyName", "")
            tags = ", ".join(f"`{t}`" for t in disc.get("mapping", {}))
            note = f"The `{field}` field selects the variant ({tags})."
            desc = node.get("description", "")
            if f"`{field}` selects" not in desc:
                node["description"] = f"{desc} {note}".strip()
        for v in node.values():
            standard_keywords_only(v)
    elif isinstance(node, list):
        for v in node:
            standard_keywords_only(v)
    return node


def schema_for(type_: type, usage: str, file_name: str) -> dict[str, Any]:
    """A standalone JSON Schema (draft 2020-12, standard keywords only) for one message type."""
    (_ref,), defs = msgspec.json.schema_components([type_], ref_template="#/$defs/{name}")
    standard_keywords_only(defs)
    for name, d in defs.items():
        _describe_tag(name, d)
    root = dict(defs.pop(type_.__name__))
    doc = root.pop("description", "")
    out: dict[str, Any] = {
        "$schema": DIALECT,
        "$id": f"urn:kpid:schema:{file_name.removesuffix('.schema.json')}",
        **root,
        "title": f"kpid {type_.__name__}",
        "description": f"{doc}\n\n{usage}\n\n{_COMMON}",
    }
    if defs:
        out["$defs"] = defs
    return out


def _describe_tag(name: str, d: dict[str, Any]) -> None:
    """Give the tag property of a tagged-union variant (``kind`` / ``type``) a description."""
    for key, prop in d.get("properties", {}).items():
        values = prop.get("enum")
        if "description" not in prop and isinstance(values, list) and len(values) == 1 and key in ("kind", "type"):
            prop["description"] = f"Selects this variant ({name}): always `{values[0]}`."


def generate_schemas() -> dict[str, dict[str, Any]]:
    """File name -> JSON Schema, for every top-level message."""
    return {name: schema_for(t, usage, name) for name, (t, usage) in SCHEMAS.items()}


def render(schema: dict[str, Any]) -> str:
    """Deterministic text of a schema: sorted keys, indent 2, UTF-8, trailing newline."""
    return json.dumps(schema, indent=2, sort_keys=True, ensure_ascii=False) + "\n"


def stale_schemas(directory: str | Path) -> list[str]:
    """Names of schema files in ``directory`` that are missing or differ from the generated ones."""
    d = Path(directory)
    stale = []
    for name, schema in generate_schemas().items():
        path = d / name
        if not path.is_file() or path.read_text(encoding="utf-8") != render(schema):
            stale.append(name)
    return stale


def write_schemas(directory: str | Path) -> list[str]:
    """Write every schema into ``directory`` (created if needed); returns the names rewritten."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    written = []
    for name, schema in generate_schemas().items():
        path = d / name
        text = render(schema)
        if not path.is_file() or path.read_text(encoding="utf-8") != text:
            path.write_text(text, encoding="utf-8")
            written.append(name)
    return written


def schemas_dir() -> Path | None:
    """Where the shipped schemas are: the repo's ``schemas/`` or the installed ``kpid/_data/schemas``."""
    here = Path(__file__).resolve().parent.parent
    for candidate in (here.parent / "schemas", here / "_data" / "schemas"):
        if candidate.is_dir():
            return candidate
    return None
