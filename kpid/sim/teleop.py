"""Keyboard teleop on the simulated robot: the client's :class:`kpid_client.teleop.Teleop`, driven
through the lockstep instead of Zenoh, to measure where the keys put the hand.

:class:`LockstepClient` stands in for :class:`kpid_client.KpidClient` (the three calls ``Teleop``
makes: ``state``, ``submit``, ``send_reference``), so the keys, the offsets, the contract and the
50 Hz target stream are exactly the user's. :func:`measure` presses keys at given times in
simulated time and records, per press sequence, the commanded offset of the selected hand and the
offset its palm reached (world frame, from the anchor), and the contact force the simulator
measured (ground truth). ``tools/teleop_accuracy.py`` prints the table the README quotes.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import numpy as np

from kpid.kernel.so3 import matrix_to_quat_wxyz
from kpid.kernel.types import HANDS
from kpid.sim.trycontract import FreeSpace

NS = 1_000_000_000


@dataclass
class _Reply:
    accepted: bool
    errors: list = field(default_factory=list)


class LockstepClient:
    """The part of :class:`kpid_client.KpidClient` that :class:`~kpid_client.teleop.Teleop` uses,
    on a :class:`~kpid.runtime.lockstep.Lockstep` (kernel time = simulated time)."""

    def __init__(self, ls):
        self.ls = ls
        self.sent = 0
        self._callbacks: list = []

    def state(self, timeout: float = 1.0) -> dict:
        """The parts of an InteractionState the teleop reads (world frame, as the daemon publishes)."""
        k = self.ls.kernel
        palms = k.kin.palms
        return {"hands": {h: {"palm_pos_m": palms[h].pos.tolist(),
                              "palm_quat_wxyz": matrix_to_quat_wxyz(palms[h].rot).tolist(),
                              "wrench_est_world": [float(x) for x in k.wrench[h]]} for h in HANDS}}

    def on_state(self, callback) -> _Subscription:
        """``callback(state)`` after every simulated control period the caller steps (:func:`measure`)."""
        self._callbacks.append(callback)
        return _Subscription(self._callbacks, callback)

    def publish(self) -> None:
        if self._callbacks:
            st = self.state()
            for cb in list(self._callbacks):
                cb(st)

    def submit(self, contract, timeout: float | None = None) -> _Reply:
        from kpid.wire import accept_contract

        data = contract if isinstance(contract, (bytes, str)) else json.dumps(contract)
        c, reply = accept_contract(data.encode() if isinstance(data, str) else data)
        if c is None:
            return _Reply(False, list(reply.errors))
        return _Reply(bool(self.ls.submit(c)))

    def send_reference(self, hand, pos_m, quat_wxyz=(1.0, 0.0, 0.0, 0.0), *, frame="pelvis", **_kw) -> int:
        self.ls.kernel.push_stream(hand, self.ls.t_ns / NS, frame, np.asarray(pos_m, dtype=float),
                                   np.asarray(quat_wxyz, dtype=float))
        self.sent += 1
        return self.sent


class _Subscription:
    def __init__(self, callbacks: list, cb):
        self._callbacks, self._cb = callbacks, cb

    def close(self) -> None:
        if self._cb in self._callbacks:
            self._callbacks.remove(self._cb)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@dataclass
class Press:
    """Press ``keys`` (one every ``interval_s``) and look ``settle_s`` after the last one."""

    keys: str
    settle_s: float = 3.0
    interval_s: float = 0.15
    label: str = ""


@dataclass
class PressResult:
    label: str
    hand: str
    commanded_m: list  # offset the keys asked for (world frame, from the anchor) [m]
    reached_m: list  # palm offset from the anchor at the end of the settle time [m]
    reached_1s_m: list  # the same, 1 s after the last press
    max_force_n: float  # largest true contact force of that hand during the press and the settle [N]
    final_force_n: float  # true contact force at the end [N]

    @property
    def error_m(self) -> list:
        return [r - c for r, c in zip(self.reached_m, self.commanded_m)]


@dataclass
class TeleopRun:
    results: list = field(default_factory=list)
    faults: list = field(default_factory=list)
    events: list = field(default_factory=list)
    contract_id: str = ""


def measure(cfg, task, presses: list[Press], *, hands=HANDS, step_m: float = 0.01, rate_hz: float = 50.0,
            contract: dict | None = None, start_s: float = 1.5, seed: int = 0,
            teleop_options: dict | None = None) -> TeleopRun:
    """Run ``presses`` one after the other on ``task``'s scene (e.g. :class:`kpid.sim.trycontract.FreeSpace`)
    with the teleop contract (``contract`` or :func:`kpid_client.teleop.teleop_contract`);
    ``teleop_options``: more keyword arguments of :class:`~kpid_client.teleop.Teleop`."""
    import msgspec
    from kpid_client.teleop import Teleop

    from kpid.runtime.lockstep import Lockstep

    cfg = msgspec.structs.replace(cfg, sim=msgspec.structs.replace(cfg.sim, seed=seed))
    ls = Lockstep(cfg, task, "kpi")
    ls.kernel.begin_calibration()
    ls.step_to(int(start_s * NS))
    client = LockstepClient(ls)
    tele = Teleop(client, hands, step_m=step_m, rate_hz=rate_hz, contract=contract, **(teleop_options or {}))
    tele.start()
    run = TeleopRun(contract_id=tele.contract["id"])
    period = round(NS / rate_hz)
    t = ls.t_ns

    def advance(seconds: float, force: list) -> None:
        nonlocal t
        end = t + round(seconds * NS)
        while t < end:
            t += period
            ls.step_to(t)
            client.publish()
            tele.tick()
            force.append(float(np.linalg.norm(ls.backend.palm_wrench_truth(tele.selected)[:3])))

    advance(1.0, [])  # the contract applies and the hands settle on their anchors
    for p in presses:
        if not p.keys:
            continue
        forces: list[float] = []
        for ch in p.keys:
            tele.key(ch)
            advance(p.interval_s, forces)
        h = tele.selected
        cmd = list(tele.offset[h])
        advance(1.0, forces)
        at_1s = _offset(ls, tele, h)
        advance(max(p.settle_s - 1.0, 0.0), forces)
        run.results.append(PressResult(label=p.label or p.keys, hand=h, commanded_m=cmd, reached_m=_offset(ls, tele, h),
                                       reached_1s_m=at_1s, max_force_n=max(forces, default=0.0),
                                       final_force_n=forces[-1] if forces else 0.0))
        if ls.guard.mode.label == "fault":
            break
    tele.close()
    run.faults = list(getattr(ls, "faults", []))
    run.events = [(e.t_ns / NS, e.kind, e.reason) for e in ls.events]
    return run


class ReadyPose(FreeSpace):
    """Free space, the arms starting in kpid's default posture (the teleop's ready pose)."""

    name = "ready"

    def initial_q_motor(self):
        from kpid.kernel.impedance import (
            DEFAULT_POSTURE_LEFT_RAD,
            DEFAULT_POSTURE_RIGHT_RAD,
        )

        from kpid.motor_order import LEFT_ARM, RIGHT_ARM

        q = super().initial_q_motor()
        q[LEFT_ARM], q[RIGHT_ARM] = DEFAULT_POSTURE_LEFT_RAD, DEFAULT_POSTURE_RIGHT_RAD
        return q


class OnTable(ReadyPose):
    """kpid's contact table (``kpid/models/scenes/contact_wall.xml``: rigid, its top 4 mm below the
    right hand in the default posture), the arms in that posture."""

    name = "table"

    @property
    def scene_path(self):
        from kpid.resources import models_dir

        return models_dir() / "scenes" / "contact_wall.xml"


def _offset(ls, tele, hand: str) -> list:
    p = ls.kernel.kin.palms[hand].pos
    return [float(a - b) for a, b in zip(p, tele.anchor_pos[hand])]


def axis_presses(step_keys: int = 3, settle_s: float = 3.0) -> list[Press]:
    """For each axis and sign: ``step_keys`` presses, look, then back to the anchor (``0``)."""
    out = []
    for key, label in (("w", "+x"), ("s", "-x"), ("a", "+y"), ("d", "-y"), ("r", "+z"), ("f", "-z")):
        out.append(Press(key * step_keys, settle_s, label=f"{label} {step_keys} cm"))
        out.append(Press("0", settle_s, label="back to the anchor"))
    return out


def summary(run: TeleopRun) -> dict:
    """Per axis press: commanded and reached offsets [cm], the error on the commanded axis and the
    largest error on the others [cm]."""
    rows = []
    for r in run.results:
        c, e = np.asarray(r.commanded_m), np.asarray(r.error_m)
        ax = int(np.argmax(np.abs(c))) if np.any(c) else None
        rows.append({
            "press": r.label, "hand": r.hand,
            "commanded_cm": [round(100 * x, 2) for x in r.commanded_m],
            "reached_cm": [round(100 * x, 2) for x in r.reached_m],
            "reached_1s_cm": [round(100 * x, 2) for x in r.reached_1s_m],
            "error_cm": round(100 * float(np.linalg.norm(e)), 2),
            "axis_error_cm": None if ax is None else round(100 * float(e[ax]), 2),
            "max_force_n": round(r.max_force_n, 2), "final_force_n": round(r.final_force_n, 2),
        })
    return {"contract": run.contract_id, "rows": rows, "faults": run.faults,
            "max_error_cm": max((x["error_cm"] for x in rows), default=math.nan)}
