"""Compiling an accepted contract outside the control loops (issue 15 §1): in the gateway, which
runs on the normal scheduler and so never preempts a SCHED_FIFO loop.

:func:`compile_for_impedance` compiles the contract (:func:`kpid.kernel.plan.compile_contract`:
bounded by the acceptance limits, up to ~15-30 ms for 256 waypoints on this machine) against the
anchor the impedance process last published (:mod:`kpid.daemon.anchor`, at most one adaptation
period old) and packs the plan for the ``contract`` slot. The impedance process only restores it
and re-anchors it (a replace blend over the few millimetres the reference moved since; the
stream's clock): its tick never compiles.
"""

from __future__ import annotations

import time

from kpid.daemon import layout as L
from kpid.daemon.anchor import read_anchor
from kpid.errors import KpidError
from kpid.kernel.plan import compile_contract
from kpid.kernel.plan_codec import pack_plan


class CompileRefused(KpidError):
    """The contract cannot be compiled now; ``path`` and ``reason`` as a rejection names them."""

    def __init__(self, path: str, reason: str, value=None):
        self.path, self.reason, self.value = path, reason, value
        super().__init__(f"{path}: {reason}" + ("" if value is None else f" (got {value!r})"))


def compile_for_impedance(contract, kstate_rec, t: float) -> tuple[bytes, float]:
    """(packed plan, compile time [s]) of ``contract`` at kernel time ``t`` [s] from the anchor in
    ``kstate_rec``. Raises :class:`CompileRefused` (no anchor yet, a plan too large) or
    :class:`kpid.kernel.plan.PlanError` (the contract cannot run from that pose)."""
    anchor = read_anchor(kstate_rec)
    if anchor is None:
        raise CompileRefused("$", "the control side has not published a pose to start from yet: try again")
    palms, frames = anchor
    t0 = time.perf_counter()
    plan = compile_contract(contract, palms, frames, t)
    data = pack_plan(plan, contract.specs)
    took = time.perf_counter() - t0
    if len(data) > L.PLAN_MAX_BYTES:
        raise CompileRefused("motions", f"compiled plan of {len(data)} bytes exceeds {L.PLAN_MAX_BYTES}", len(data))
    return data, took
