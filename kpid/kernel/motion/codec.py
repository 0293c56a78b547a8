"""A motion core as plain data: arrays and scalars, no code (issue 15 §1).

The daemon compiles a contract in the gateway (normal scheduler) and hands the impedance process
(SCHED_FIFO) the compiled cores ready to step, through shared memory. :func:`core_to_data` takes a
core's state apart into :data:`Value` trees (numbers, strings, raw float arrays, tuples, small
dicts, and objects of the allow-listed classes :data:`CLASSES` only); :func:`core_from_data` puts
it back without recomputing anything: the arrays are the bytes the compiler produced (read-only
views; a writeable one is copied), so the restored core samples bit for bit like the original.
Unlike pickle, decoding runs no code a payload names: a class outside the allow-list, a dtype
other than float64 / int64 / bool, or a field the class does not declare is a :class:`CoreCodecError`
naming it.

A class lists its shipped state in ``STATE`` (attribute names) when it derives the rest on first
use (the waypoints core's per-segment tables); otherwise every attribute set on the instance is
shipped. After restoring, a class's ``_lazy()`` (if it has one) resets those caches.
"""

from __future__ import annotations

import msgspec
import numpy as np

from kpid.errors import KpidError
from kpid.kernel.motion.base import MotionCore, MotionSample, _Slerp
from kpid.kernel.motion.circle import CircleCore
from kpid.kernel.motion.hold import HoldCore
from kpid.kernel.motion.line import LineCore
from kpid.kernel.motion.stream import StreamCore
from kpid.kernel.motion.waypoints import WaypointsCore

__all__ = ["CLASSES", "Arr", "CoreCodecError", "Dct", "Obj", "Tup", "Value", "core_from_data", "core_to_data"]

#: The classes a shipped core may contain, by name.
CLASSES: dict[str, type] = {c.__name__: c for c in (HoldCore, LineCore, CircleCore, WaypointsCore, StreamCore,
                                                      _Slerp, MotionSample)}
_DTYPES = ("<f8", "<i8", "|b1")
_MAX_DEPTH = 8
_PLAIN = (type(None), bool, int, float, str)


class CoreCodecError(KpidError):
    """A core that cannot be shipped, or data that is not a shipped core. Carries the offending value."""

    def __init__(self, reason: str, value=None):
        self.reason, self.value = reason, value
        super().__init__(reason if value is None else f"{reason}: {value!r}")


class Arr(msgspec.Struct, tag="a", array_like=True):
    """A numpy array: dtype, shape and the raw bytes (C order)."""

    dtype: str
    shape: list[int]
    data: bytes
    writeable: bool = False


class Obj(msgspec.Struct, tag="o", array_like=True):
    """An instance of an allow-listed class, by its attributes."""

    cls: str
    fields: dict[str, Value]


class Tup(msgspec.Struct, tag="t", array_like=True):
    items: list[Value]


class Dct(msgspec.Struct, tag="d", array_like=True):
    items: dict[str, Value]


Value = None | bool | int | float | str | Arr | Obj | Tup | Dct


def _fields(obj) -> tuple[str, ...]:
    names = getattr(type(obj), "STATE", None)
    if names is not None:
        return tuple(names)
    out = list(getattr(obj, "__dict__", {}))
    for klass in type(obj).__mro__:
        for n in getattr(klass, "__slots__", ()):
            if n not in out and hasattr(obj, n):
                out.append(n)
    return tuple(out)


def _enc(x, path: str, depth: int) -> Value:
    if depth > _MAX_DEPTH:
        raise CoreCodecError(f"{path}: nested deeper than {_MAX_DEPTH}")
    if x is None or isinstance(x, (bool, int, float, str)):
        return x
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        a = np.ascontiguousarray(x)
        if a.dtype.str not in _DTYPES:
            raise CoreCodecError(f"{path}: array dtype not shippable", a.dtype.str)
        return Arr(a.dtype.str, list(a.shape), a.tobytes(), bool(x.flags.writeable))
    if isinstance(x, tuple):
        return Tup([_enc(v, f"{path}[{i}]", depth + 1) for i, v in enumerate(x)])
    if isinstance(x, dict):
        if not all(isinstance(k, str) for k in x):
            raise CoreCodecError(f"{path}: dict keys must be strings", list(x))
        return Dct({k: _enc(v, f"{path}.{k}", depth + 1) for k, v in x.items()})
    name = type(x).__name__
    if CLASSES.get(name) is not type(x):
        raise CoreCodecError(f"{path}: class not shippable (allowed: {', '.join(CLASSES)})", name)
    return Obj(name, {f: _enc(getattr(x, f), f"{path}.{f}", depth + 1) for f in _fields(x)})


def _dec(v: Value, path: str, depth: int):
    if depth > _MAX_DEPTH:
        raise CoreCodecError(f"{path}: nested deeper than {_MAX_DEPTH}")
    if isinstance(v, Arr):
        if v.dtype not in _DTYPES:
            raise CoreCodecError(f"{path}: array dtype not allowed (allowed: {', '.join(_DTYPES)})", v.dtype)
        a = np.frombuffer(v.data, dtype=v.dtype)
        try:
            a = a.reshape(v.shape)
        except ValueError:
            raise CoreCodecError(f"{path}: {len(v.data)} bytes do not make shape", v.shape) from None
        return a.copy() if v.writeable else a  # frombuffer of bytes: read-only, as the cores keep them
    if isinstance(v, Tup):  # numbers as they are (a waypoints core's 257 knot times cost ~10 µs, not ~200)
        return tuple(x if type(x) in _PLAIN else _dec(x, f"{path}[{i}]", depth + 1) for i, x in enumerate(v.items))
    if isinstance(v, Dct):
        return {k: _dec(x, f"{path}.{k}", depth + 1) for k, x in v.items.items()}
    if isinstance(v, Obj):
        cls = CLASSES.get(v.cls)
        if cls is None:
            raise CoreCodecError(f"{path}: class not allowed (allowed: {', '.join(CLASSES)})", v.cls)
        allowed = getattr(cls, "STATE", None)
        obj = cls.__new__(cls)
        for f, x in v.fields.items():
            if allowed is not None and f not in allowed:
                raise CoreCodecError(f"{path}: {v.cls} has no shipped field", f)
            if f.startswith("__"):
                raise CoreCodecError(f"{path}: field not allowed", f)
            setattr(obj, f, _dec(x, f"{path}.{f}", depth + 1))
        lazy = getattr(obj, "_lazy", None)
        if lazy is not None:
            lazy()
        return obj
    return v


def core_to_data(core: MotionCore) -> Obj:
    """The core's state as plain data (:class:`CoreCodecError` for a core that holds something else)."""
    if not isinstance(core, MotionCore):
        raise CoreCodecError("not a motion core", type(core).__name__)
    return _enc(core, "core", 0)


def core_from_data(data: Obj) -> MotionCore:
    """The core :func:`core_to_data` took apart (:class:`CoreCodecError` naming what is not allowed)."""
    core = _dec(data, "core", 0)
    if not isinstance(core, MotionCore):
        raise CoreCodecError("not a motion core", type(core).__name__)
    return core
