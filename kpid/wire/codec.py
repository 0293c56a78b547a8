"""JSON encoding and decoding of wire messages.

Encoders and decoders are built once at import. Decoding failures raise
:class:`kpid.errors.ValidationError` listing *every* type and bound problem with its field
path (``specs[0].hand``), not msgspec's first one.
"""

from __future__ import annotations

import json
from typing import Any, TypeVar

import msgspec

from kpid.errors import ValidationError
from kpid.wire import limits as L
from kpid.wire import paths, structural
from kpid.wire.contract import Contract
from kpid.wire.events import Event
from kpid.wire.mode import ModeCommand, ModeReply
from kpid.wire.reference import Reference
from kpid.wire.reply import FieldError, SubmitReply
from kpid.wire.state import InteractionState
from kpid.wire.status import Status

T = TypeVar("T")

MESSAGE_TYPES: tuple[type, ...] = (
    Contract,
    Reference,
    InteractionState,
    Event,
    Status,
    ModeCommand,
    ModeReply,
    SubmitReply,
)
"""Every top-level wire message type."""

def enc_hook(obj: Any) -> Any:
    """Encode what msgspec does not know: numpy arrays and scalars (anything with ``tolist``)."""
    tolist = getattr(obj, "tolist", None)
    if tolist is not None:
        return tolist()
    raise NotImplementedError(f"cannot encode objects of type {type(obj).__name__}")


_ENCODER = msgspec.json.Encoder(enc_hook=enc_hook)
_DECODERS: dict[Any, msgspec.json.Decoder] = {t: msgspec.json.Decoder(t) for t in MESSAGE_TYPES}

Data = bytes | bytearray | memoryview | str


def encode(msg: Any) -> bytes:
    """Encode a wire message as compact JSON (fields in declaration order; NaN/inf become null).

    Fields may hold numpy arrays or scalars (e.g. ``stiffness=K.ravel()``); they encode as lists
    and numbers.
    """
    return _ENCODER.encode(msg)


def _decoder(type_: Any) -> msgspec.json.Decoder:
    dec = _DECODERS.get(type_)
    if dec is None:
        dec = _DECODERS[type_] = msgspec.json.Decoder(type_)
    return dec


def decode(data: Data, type_: type[T]) -> T:
    """Decode JSON ``data`` into ``type_``, checking field types and bounds (not cross-field rules;
    use :func:`kpid.wire.validate.decode_contract` / ``decode_reference`` for those).

    Raises ValidationError with every (path, reason) found (at most MAX_ISSUES, then a count);
    the path ``$`` names the whole message.
    """
    try:
        return decode_all_issues(data, type_)
    except ValidationError as e:
        raise ValidationError(cap_issues(e.issues)) from None


def decode_all_issues(data: Data, type_: type[T]) -> T:
    """:func:`decode` without the cap on the number of issues (for callers that add their own)."""
    if len(data) > L.MAX_MESSAGE_BYTES:
        raise ValidationError([(paths.ROOT, f"message too large: {len(data)} bytes, at most {L.MAX_MESSAGE_BYTES}")])
    try:
        return _decoder(type_).decode(data)
    except msgspec.ValidationError as e:
        raise ValidationError(type_issues(data, type_, str(e))) from None
    except msgspec.DecodeError as e:
        raise ValidationError([(paths.ROOT, f"not valid JSON: {e}")]) from None


def loads_lenient(data: Data) -> Any:
    """Parse JSON into builtins, accepting what msgspec rejects as out of range (1e999 -> inf)."""
    if isinstance(data, memoryview):
        data = data.tobytes()
    return json.loads(data)


def type_issues(data: Data, type_: Any, first_error: str | None = None) -> list[tuple[str, str]]:
    """Every type/bound problem of JSON ``data`` against ``type_`` (slow path, for rejections)."""
    try:
        raw = loads_lenient(data)
    except (ValueError, UnicodeDecodeError) as e:
        return [(paths.ROOT, f"not valid JSON: {e}")]
    issues = structural.collect(raw, type_)
    if not issues and first_error is not None:
        issues = [paths.from_msgspec(paths.ROOT, first_error)]
    return issues


def cap_issues(issues: list[tuple[str, str]]) -> list[tuple[str, str]]:
    """At most MAX_ISSUES problems, plus one line counting the rest."""
    if len(issues) <= L.MAX_ISSUES:
        return issues
    more = len(issues) - L.MAX_ISSUES
    return issues[: L.MAX_ISSUES] + [(paths.ROOT, f"{more} more problems not listed")]


def field_errors(issues: list[tuple[str, str]]) -> list[FieldError]:
    """(path, reason) pairs as FieldError structs (for SubmitReply / Event), at most MAX_ISSUES + 1."""
    from kpid.wire.scan import printable  # lone surrogates cannot be encoded into a reply

    return [FieldError(path=printable(p), reason=printable(r)) for p, r in cap_issues(issues)]
