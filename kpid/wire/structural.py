"""Collect *every* type and bound error of a JSON-like value against a wire type.

msgspec stops at the first error. When it fails, this walker visits the value field by field
(using msgspec itself for each leaf), so a rejection lists all problems at once with their
paths. It is the slow path: valid messages never reach it.
"""

from __future__ import annotations

import math
import re
import types
from typing import Annotated, Any, Literal, Union, get_args, get_origin

import msgspec

from kpid.wire import paths
from kpid.wire.norms import finite_numbers, unit_kind, unit_norm_issue

_UNION_ORIGINS = (Union, types.UnionType)


def collect(value: Any, tp: Any, path: str = paths.ROOT) -> list[tuple[str, str]]:
    """Every (path, reason) at which ``value`` (builtins, as from ``json.loads``) fails ``tp``."""
    out: list[tuple[str, str]] = []
    _collect(value, tp, path, out)
    return out


def _unwrap(tp: Any) -> tuple[Any, list[msgspec.Meta]]:
    metas: list[msgspec.Meta] = []
    while get_origin(tp) is Annotated:
        args = get_args(tp)
        tp = args[0]
        metas.extend(m for m in args[1:] if isinstance(m, msgspec.Meta))
    return tp, metas


def _is_struct(tp: Any) -> bool:
    return isinstance(tp, type) and issubclass(tp, msgspec.Struct)


def _describe(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _collect(value: Any, tp: Any, path: str, out: list[tuple[str, str]]) -> None:
    try:
        msgspec.convert(value, tp)
        return
    except msgspec.ValidationError as e:
        error = str(e)
    before = len(out)
    _drill(value, tp, path, out)
    if len(out) == before:
        where, reason = paths.from_msgspec(path, error)
        if where == path and not isinstance(value, (dict, list)):
            reason = with_value(reason, value)
        out.append((where, reason))


_GOT_TYPE = re.compile(r", got `([^`]+)`$")


def with_value(reason: str, value: Any) -> str:
    """msgspec's reason with the offending value: ``Expected `str`, got 42 (`int`)`` (msgspec's own
    ``got `int``` is kept as the value's type, never doubled), ``Expected `float` > 0.0, got -1``."""
    m = _GOT_TYPE.search(reason)
    if m:
        return f"{reason[: m.start()]}, got {_describe(value)} (`{m.group(1)}`)"
    return f"{reason}, got {_describe(value)}"


def _drill(value: Any, tp: Any, path: str, out: list[tuple[str, str]]) -> None:
    base, metas = _unwrap(tp)
    if isinstance(value, float) and not math.isfinite(value):
        out.append((path, f"must be a finite number, got {value!r}"))
        return
    origin = get_origin(base)
    if origin in _UNION_ORIGINS:
        _drill_union(value, base, path, out)
    elif _is_struct(base):
        _drill_struct(value, base, path, out)
    elif origin is list:
        if isinstance(value, list):
            if _check_length(value, metas, path, out):
                return  # too long: do not visit every item of an oversized list
            (item_tp,) = get_args(base)
            for i, item in enumerate(value):
                _collect(item, item_tp, paths.index(path, i), out)
    elif origin is tuple:
        args = get_args(base)
        what = next((unit_kind(m.extra) for m in metas if unit_kind(m.extra)), None)
        if what is not None and finite_numbers(value, len(args)):
            # a unit vector out of its component bounds: the norm rule says why, with the fix
            out.append((path, unit_norm_issue(value, what) or "must be a unit vector"))
            return
        if isinstance(value, list) and len(value) == len(args) and Ellipsis not in args:
            for i, (item, item_tp) in enumerate(zip(value, args)):
                _collect(item, item_tp, paths.index(path, i), out)
    elif origin is dict:
        if isinstance(value, dict):
            _key_tp, val_tp = get_args(base)
            for k, v in value.items():
                _collect(v, val_tp, paths.join(path, str(k)), out)
    elif origin is Literal:
        choices = ", ".join(str(c) for c in get_args(base))
        out.append((path, f"invalid value {_describe(value)}; choices: {choices}"))


def _check_length(value: list, metas: list[msgspec.Meta], path: str, out: list[tuple[str, str]]) -> bool:
    """Report length violations; True if the list is longer than allowed."""
    too_long = False
    for m in metas:
        if m.min_length is not None and len(value) < m.min_length:
            out.append((path, "must not be empty" if m.min_length == 1 else f"needs at least {m.min_length} items, got {len(value)}"))
        if m.max_length is not None and len(value) > m.max_length:
            out.append((path, f"at most {m.max_length} items allowed, got {len(value)}"))
            too_long = True
    return too_long


def _drill_union(value: Any, base: Any, path: str, out: list[tuple[str, str]]) -> None:
    members = [a for a in get_args(base) if a is not type(None)]
    if len(members) == 1:
        _drill(value, members[0], path, out)
        return
    structs = [m for m in (_unwrap(a)[0] for a in members) if _is_struct(m)]
    if len(structs) != len(members) or not structs:
        return
    tag_field = structs[0].__struct_config__.tag_field
    if tag_field is None:
        return
    by_tag = {s.__struct_config__.tag: s for s in structs}
    choices = ", ".join(str(t) for t in by_tag)
    if not isinstance(value, dict):
        out.append((path, f"expected an object with `{tag_field}` one of: {choices}; got {_describe(value)}"))
        return
    if tag_field not in value:
        out.append((paths.join(path, tag_field), f"required field is missing; choices: {choices}"))
        return
    tag = value[tag_field]
    cls = by_tag.get(tag) if isinstance(tag, (str, int)) and not isinstance(tag, bool) else None
    if cls is None:
        out.append((paths.join(path, tag_field), f"invalid value {_describe(value[tag_field])}; choices: {choices}"))
        return
    _drill_struct(value, cls, path, out)


def _drill_struct(value: Any, cls: type[msgspec.Struct], path: str, out: list[tuple[str, str]]) -> None:
    if not isinstance(value, dict):
        out.append((path, f"expected an object ({cls.__name__}), got {_describe(value)}"))
        return
    fields = msgspec.structs.fields(cls)
    known = {f.encode_name: f for f in fields}
    tag_field = cls.__struct_config__.tag_field
    for key in value:
        if key not in known and key != tag_field:
            names = ", ".join(known)
            out.append((paths.join(path, str(key)), f"unknown field; {cls.__name__} has: {names}"))
    for name, f in known.items():
        if name not in value:
            if f.required:
                out.append((paths.join(path, name), "required field is missing"))
            continue
        _collect(value[name], f.type, paths.join(path, name), out)

