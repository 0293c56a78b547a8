"""Issues in field order: the order of the fields in the message type, items by index.

A rejection lists type problems and rule violations together, sorted by where they are: the
fields of a Struct in declaration order (unknown fields first, then the tag, then the declared
ones), list and tuple items by index, the whole message (``$``) before everything. The sort is
stable, so two problems of one field keep the order they were found in (the type's first).
"""

from __future__ import annotations

import re
import types
from typing import Annotated, Any, Union, get_args, get_origin

import msgspec

from kpid.wire import paths

_TOKEN = re.compile(r"\[(\d+)\]|([^.\[\]]+)")
_UNIONS = (Union, types.UnionType)


def _unwrap(tp: Any) -> Any:
    while get_origin(tp) is Annotated:
        tp = get_args(tp)[0]
    return tp


def _tokens(path: str) -> list[str | int]:
    if path == paths.ROOT:
        return []
    return [int(i) if i else name for i, name in _TOKEN.findall(path.removeprefix(paths.ROOT))]


def _select(tp: Any, value: Any) -> Any:
    """The Struct (or other type) ``value`` is read as: a union's member by its tag, None dropped."""
    tp = _unwrap(tp)
    if get_origin(tp) not in _UNIONS:
        return tp
    members = [_unwrap(a) for a in get_args(tp) if a is not type(None)]
    if len(members) == 1:
        return _select(members[0], value)
    for m in members:
        if isinstance(m, type) and issubclass(m, msgspec.Struct) and isinstance(value, dict):
            cfg = m.__struct_config__
            if cfg.tag_field is not None and value.get(cfg.tag_field) == cfg.tag:
                return m
    return None


def path_key(path: str, raw: Any, tp: Any) -> tuple:
    """Sort key of ``path`` in a message ``raw`` (JSON builtins) of type ``tp``."""
    key = []
    for tok in _tokens(path):
        cur = _select(tp, raw)
        if isinstance(tok, int):
            key.append((1, tok, ""))
            origin = get_origin(cur) if cur is not None else None
            args = get_args(cur) if cur is not None else ()
            tp = args[0] if origin is list and args else (args[tok] if origin is tuple and tok < len(args) else None)
            raw = raw[tok] if isinstance(raw, list) and tok < len(raw) else None
            continue
        if isinstance(cur, type) and issubclass(cur, msgspec.Struct):
            fields = msgspec.structs.fields(cur)
            names = [f.encode_name for f in fields]
            if tok in names:
                i = names.index(tok)
                key.append((1, i, ""))
                tp = fields[i].type
            elif tok == cur.__struct_config__.tag_field:
                key.append((0, 1, ""))
                tp = None
            else:
                key.append((0, 0, tok))
                tp = None
        else:
            key.append((2, 0, tok))
            tp = None
        raw = raw.get(tok) if isinstance(raw, dict) else None
    return tuple(key)


def in_field_order(issues: list[tuple[str, str]], raw: Any, tp: Any) -> list[tuple[str, str]]:
    """``issues`` sorted by field order (stable)."""
    return sorted(issues, key=lambda it: path_key(it[0], raw, tp))
