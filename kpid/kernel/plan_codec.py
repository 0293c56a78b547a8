"""A compiled contract (:class:`~kpid.kernel.plan.ContractPlan`) as bytes, compiled in one process
and run in another (issue 15 §1).

The daemon's gateway compiles every accepted contract (:func:`kpid.kernel.plan.compile_contract`)
from the pose the impedance process last published, and ships the plan to it through the
``contract`` slot; the impedance process restores it (:func:`unpack_plan`: a copy of what was
compiled, no computation) and applies it at a tick boundary. Format: msgpack of
:class:`PlanData`, the cores as :mod:`kpid.kernel.motion.codec` plain data, the specs as the
contract's wire specs (a few, small). :data:`VERSION` changes when the format does; a plan of
another version, or bytes that are not a plan, are a :class:`PlanCodecError`.
"""

from __future__ import annotations

import msgspec

from kpid.errors import KpidError
from kpid.kernel.motion.codec import Obj, core_from_data, core_to_data
from kpid.kernel.plan import ContractPlan, specs_from_wire
from kpid.kernel.types import HANDS
from kpid.wire import Spec

__all__ = ["VERSION", "PlanCodecError", "PlanData", "pack_plan", "unpack_plan"]

VERSION = 1


class PlanCodecError(KpidError):
    """Bytes that are not a plan of this version. Carries the offending value."""

    def __init__(self, reason: str, value=None):
        self.reason, self.value = reason, value
        super().__init__(reason if value is None else f"{reason}: {value!r}")


class PlanData(msgspec.Struct, array_like=True):
    version: int
    contract_id: str
    moving: dict[str, bool]
    duration_s: float | None
    timeout_s: float | None
    open_ended: bool
    specs: list[Spec]
    cores: dict[str, Obj]


_ENC = msgspec.msgpack.Encoder()
_DEC = msgspec.msgpack.Decoder(PlanData)


def pack_plan(plan: ContractPlan, specs: list[Spec]) -> bytes:
    """``plan`` (compiled from a contract whose wire specs are ``specs``) as bytes."""
    return _ENC.encode(PlanData(VERSION, plan.contract_id, dict(plan.moving), plan.duration_s, plan.timeout_s,
                                plan.open_ended, list(specs), {h: core_to_data(plan.cores[h]) for h in HANDS}))


def unpack_plan(data: bytes) -> ContractPlan:
    """The plan :func:`pack_plan` wrote (its cores restored bit for bit)."""
    try:
        d = _DEC.decode(data)
    except (msgspec.DecodeError, msgspec.ValidationError) as exc:
        raise PlanCodecError("not a compiled plan", str(exc)) from None
    if d.version != VERSION:
        raise PlanCodecError(f"plan format version {d.version}, this kpid reads {VERSION}", d.version)
    if set(d.cores) != set(HANDS) or set(d.moving) != set(HANDS):
        raise PlanCodecError(f"a plan has a core and a moving flag for each of {HANDS}", sorted(d.cores))
    return ContractPlan(d.contract_id, {h: core_from_data(d.cores[h]) for h in HANDS}, dict(d.moving),
                        specs_from_wire(d.specs), d.duration_s, d.timeout_s, open_ended=d.open_ended)
