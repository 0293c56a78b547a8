"""A tolerant token pass over a rejected JSON message: where its problems are, field by field.

msgspec reports malformed JSON at a byte offset (``... (byte 797)``) or not at all (``Invalid
UTF-8 encoded string``), and Python's ``json`` recurses (``maximum recursion depth exceeded``) and
accepts ``NaN``. :func:`scan` reads the message once, token by token (a C regex, no recursion),
keeping the path of the value it is in, and reports, each at the deepest field it can name:

- nesting deeper than :data:`kpid.wire.limits.MAX_NESTING` (at the container that crosses it; the
  scan stops there, and nothing else is parsed);
- ``NaN``, ``Infinity`` and ``-Infinity`` tokens (not JSON);
- strings that are not valid UTF-8, or hold a lone UTF-16 surrogate (``"\\ud800"``).

:func:`path_at` maps a byte offset (msgspec's) to the path of the value it falls in. Both run only
on the rejection path; neither raises.
"""

from __future__ import annotations

import json
import re
from typing import Any

from kpid.wire import limits as L
from kpid.wire import paths

_TOKEN = re.compile(rb'"(?:[^"\\]|\\.)*"?|[\[\]{}:,]|[^\s\[\]{}:,"]+', re.S)
_NOT_JSON = {b"NaN": "NaN", b"Infinity": "Infinity", b"-Infinity": "-Infinity",
             b"+Infinity": "+Infinity", b"-NaN": "-NaN", b"inf": "inf", b"-inf": "-inf", b"nan": "nan"}


def printable(s: str) -> str:
    """``s`` with lone surrogates (which UTF-8 cannot encode) written as ``\\udXXX`` escapes."""
    try:
        s.encode("utf-8")
        return s
    except UnicodeEncodeError:
        return s.encode("utf-8", "backslashreplace").decode("utf-8")


def _as_bytes(data: Any) -> bytes:
    if isinstance(data, str):
        return data.encode("utf-8", "surrogatepass")
    if isinstance(data, memoryview):
        return data.tobytes()
    return bytes(data)


class _Walk:
    """The path of the current value while the tokens go by."""

    def __init__(self) -> None:
        self.stack: list[list] = []  # [kind, key-or-index, expecting_key]

    @property
    def depth(self) -> int:
        return len(self.stack)

    def path(self, *, container: bool = False) -> str:
        """Path of the value at the current position (``container``: of the innermost container)."""
        p = paths.ROOT
        frames = self.stack[:-1] if container else self.stack
        for kind, at, expecting_key in frames:
            if kind == "[":
                p = paths.index(p, at)
            elif at is not None and not expecting_key:
                p = paths.join(p, at)
        return p

    def token(self, tok: bytes) -> None:
        top = self.stack[-1] if self.stack else None
        if tok in (b"{", b"["):
            self.stack.append([tok.decode(), 0 if tok == b"[" else None, tok == b"{"])
        elif tok in (b"}", b"]"):
            if self.stack:
                self.stack.pop()
        elif tok == b":":
            if top is not None and top[0] == "{":
                top[2] = False
        elif tok == b",":
            if top is not None:
                if top[0] == "[":
                    top[1] += 1
                else:
                    top[1], top[2] = None, True
        elif top is not None and top[0] == "{" and top[2] and tok.startswith(b'"'):
            top[1] = _key(tok)


def _key(tok: bytes) -> str:
    try:
        return printable(json.loads(tok))
    except (ValueError, UnicodeDecodeError):
        return printable(tok[1:-1].decode("utf-8", "replace"))


def _field_of(path: str) -> str:
    """``path`` without its trailing list indices: the field that holds the (nested) lists."""
    field = re.sub(r"(\[\d+\])+$", "", path)
    return field or paths.ROOT


def _string_problem(tok: bytes, at: int) -> str | None:
    try:
        text = tok.decode("utf-8")
    except UnicodeDecodeError as e:
        return f"string is not valid UTF-8 (byte {at + e.start})"
    if not tok.endswith(b'"') or len(tok) < 2:
        return None  # unterminated: msgspec's own message says so
    try:
        value = json.loads(text)
    except ValueError:
        return None
    try:
        value.encode("utf-8")
    except UnicodeEncodeError as e:
        return f"string holds a lone UTF-16 surrogate ({value[e.start].encode('unicode_escape').decode()}), not valid UTF-8 text"
    return None


def scan(data: Any) -> list[tuple[str, str]]:
    """Problems of JSON ``data`` that a parser reports badly or not at all, as (path, reason)."""
    try:
        return _scan(_as_bytes(data))
    except Exception:  # noqa: BLE001 - a tolerant pass must never make a rejection fail
        return []


def _scan(b: bytes) -> list[tuple[str, str]]:
    walk = _Walk()
    out: list[tuple[str, str]] = []
    for m in _TOKEN.finditer(b):
        tok = m.group()
        if tok in (b"{", b"[") and walk.depth >= L.MAX_NESTING:
            out.append((_field_of(walk.path()), f"nested deeper than {L.MAX_NESTING} levels (byte {m.start()}); "
                                                "the message was not parsed further"))
            return out
        if tok.startswith(b'"'):
            in_key = bool(walk.stack) and walk.stack[-1][0] == "{" and walk.stack[-1][2]
            why = _string_problem(tok, m.start())
            if why is not None:
                if in_key:
                    out.append((paths.join(walk.path(), _key(tok)), "the field's name: " + why))
                else:
                    out.append((walk.path(), why))
        elif tok in _NOT_JSON:
            out.append((walk.path(), f"{_NOT_JSON[tok]} is not valid JSON: a number must be finite (byte {m.start()})"))
        if len(out) > L.MAX_ISSUES:
            break
        walk.token(tok)
    return out


_BYTE = re.compile(r"\(byte (\d+)\)")


def path_at(data: Any, offset: int) -> str:
    """Path of the value in which byte ``offset`` of JSON ``data`` falls (``$`` if none)."""
    try:
        b = _as_bytes(data)
        walk = _Walk()
        for m in _TOKEN.finditer(b):
            if m.start() >= offset or m.end() > offset:
                tok = m.group()
                if tok in (b"}", b"]", b",", b":"):
                    return walk.path(container=tok in (b"}", b"]"))
                return walk.path()
            walk.token(m.group())
        return walk.path() if walk.stack else paths.ROOT
    except Exception:  # noqa: BLE001
        return paths.ROOT


def decode_error_at(data: Any, message: str) -> str:
    """The path a msgspec DecodeError message's ``(byte N)`` points into, or ``$``."""
    m = _BYTE.search(message)
    if m is not None:
        return path_at(data, int(m.group(1)))
    if "truncated" in message:  # the value that was being read when the data ran out
        return path_at(data, len(_as_bytes(data)))
    return paths.ROOT
