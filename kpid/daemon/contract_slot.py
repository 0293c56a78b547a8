"""The ``contract`` slot: the newest accepted contract and its compiled plan, from the gateway to
the control side.

Layout: ``[i64 contract seq][i64 accepted_ns][i64 JSON bytes]`` (:data:`kpid.daemon.layout.CONTRACT_HDR`
bytes), the contract's JSON, then its plan (:mod:`kpid.kernel.plan_codec`; empty when none was
compiled). The gateway writes it (:func:`write_contract`); the impedance process applies the plan
(:func:`read_plan`: it never compiles, issue 15 §1) and the adaptation process adapts to the
contract's specs (:func:`read_contract`).
"""

from __future__ import annotations

import numpy as np

from kpid.daemon import layout as L


def write_contract(slot, seq: int, accepted_ns: int, body: bytes, plan: bytes = b"") -> None:
    """Publish contract number ``seq`` (its normalised JSON ``body`` and its packed ``plan``),
    accepted at ``accepted_ns``."""
    slot.write(np.array([seq, accepted_ns, len(body)], dtype=np.int64).tobytes() + bytes(body) + bytes(plan))


def _parts(slot, want_seq: int | None):
    _s, data = slot.read_bytes()
    if data is None or len(data) < L.CONTRACT_HDR:
        return None
    seq, acc, n = (int(x) for x in np.frombuffer(data[: L.CONTRACT_HDR], dtype=np.int64))
    if want_seq is not None and seq != want_seq:
        return None
    end = L.CONTRACT_HDR + n
    return seq, acc, data[L.CONTRACT_HDR:end], data[end:]


def read_contract(slot, want_seq: int | None = None):
    """(seq, accepted_ns, Contract) of the slot, or None (empty, or not ``want_seq``)."""
    from kpid.wire import Contract, decode

    got = _parts(slot, want_seq)
    if got is None:
        return None
    seq, acc, body, _plan = got
    return seq, acc, decode(body, Contract)


def read_plan(slot, want_seq: int | None = None):
    """(seq, accepted_ns, packed plan bytes) of the slot, or None (empty, or not ``want_seq``). The
    plan is ``b""`` when the writer compiled none; :func:`kpid.kernel.plan_codec.unpack_plan` reads it."""
    got = _parts(slot, want_seq)
    if got is None:
        return None
    seq, acc, _body, plan = got
    return seq, acc, plan


def last_seq(slot) -> int:
    """The sequence number of the contract in the slot (0 when empty)."""
    _s, data = slot.read_bytes()
    if data is None or len(data) < L.CONTRACT_HDR:
        return 0
    return int(np.frombuffer(data[:8], dtype=np.int64)[0])
