"""A message that failed its type checks, rebuilt field by field so the rules can still run on it.

:func:`partial` turns JSON builtins into the wire Struct they should be, converting each field on
its own: a field whose value has the right type holds it (converted, as msgspec would), a field
that does not holds :data:`BROKEN` (its problem is already reported by
:mod:`kpid.wire.structural`). Structs, tagged unions (selected by their tag), optional values,
lists and fixed-length tuples of them are rebuilt recursively; anything else is converted whole.
So a bad ``frame`` leaves the ``axis`` of the same direction to the unit-norm rule, and a type
error in one spec leaves the other specs, and that spec's other fields, to theirs.

Struct constructors do not check types, so the rebuilt object is an instance of the right class
(``isinstance`` works) whose broken fields the rules skip.
"""

from __future__ import annotations

import types
from typing import Annotated, Any, Union, get_args, get_origin

import msgspec


class _Broken:
    __slots__ = ()

    def __repr__(self) -> str:
        return "BROKEN"


BROKEN: Any = _Broken()
"""Stands for a part that failed its type check (reported by the type walker): rules skip it."""

_UNIONS = (Union, types.UnionType)


def _unwrap(tp: Any) -> Any:
    while get_origin(tp) is Annotated:
        tp = get_args(tp)[0]
    return tp


def _max_length(tp: Any) -> int | None:
    """The ``max_length`` a type's Annotated metadata sets, if any."""
    out = None
    while get_origin(tp) is Annotated:
        args = get_args(tp)
        for m in args[1:]:
            if isinstance(m, msgspec.Meta) and m.max_length is not None:
                out = m.max_length if out is None else min(out, m.max_length)
        tp = args[0]
    return out


def _is_struct(tp: Any) -> bool:
    return isinstance(tp, type) and issubclass(tp, msgspec.Struct)


def partial(value: Any, tp: Any) -> Any:
    """``value`` (JSON builtins) as ``tp`` with every ill-typed part replaced by :data:`BROKEN`."""
    try:
        return msgspec.convert(value, tp)
    except (msgspec.ValidationError, TypeError):
        pass
    base = _unwrap(tp)
    origin = get_origin(base)
    if origin in _UNIONS:
        return _union(value, base)
    if _is_struct(base):
        return _struct(value, base)
    if origin is list and isinstance(value, list):
        limit = _max_length(tp)
        if limit is not None and len(value) > limit:
            return BROKEN  # too long (reported once, as the type walker does): its items are not checked
        (item_tp,) = get_args(base)
        return [partial(v, item_tp) for v in value]
    if origin is tuple and isinstance(value, list):
        args = get_args(base)
        if len(args) == len(value) and Ellipsis not in args:
            return tuple(partial(v, a) for v, a in zip(value, args))
    return BROKEN


def _union(value: Any, base: Any) -> Any:
    members = [a for a in get_args(base) if a is not type(None)]
    if value is None:
        return None if len(members) < len(get_args(base)) else BROKEN
    if len(members) == 1:
        return partial(value, members[0])
    structs = [_unwrap(m) for m in members]
    if not all(_is_struct(s) for s in structs) or not isinstance(value, dict):
        return BROKEN
    tag_field = structs[0].__struct_config__.tag_field
    by_tag = {s.__struct_config__.tag: s for s in structs}
    cls = by_tag.get(value.get(tag_field)) if isinstance(value.get(tag_field), str) else None
    return BROKEN if cls is None else _struct(value, cls)


def _struct(value: Any, cls: type) -> Any:
    if not isinstance(value, dict):
        return BROKEN
    kwargs = {}
    for f in msgspec.structs.fields(cls):
        if f.encode_name in value:
            kwargs[f.name] = partial(value[f.encode_name], f.type)
        elif f.required:
            kwargs[f.name] = BROKEN
        elif f.default_factory is not msgspec.NODEFAULT:
            kwargs[f.name] = f.default_factory()
        else:
            kwargs[f.name] = f.default
    return cls(**kwargs)


def ok(x: Any) -> bool:
    """The part is usable: present and well typed (not :data:`BROKEN`)."""
    return x is not BROKEN
