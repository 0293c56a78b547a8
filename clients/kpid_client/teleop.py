"""Keyboard teleoperation of the palms through a running kpid daemon (zenoh only, like the rest
of ``kpid_client``).

:class:`Teleop` anchors each hand at its measured palm pose (from one InteractionState),
submits a teleop contract (both hands on ``stream`` motions; by default compliant in every
direction with the force held under ``force_limit_n``), then streams a palm target per hand at
``rate_hz`` on ``kpi/<robot>/reference/<hand>``: the anchor plus an offset the keys move.

Keys (one selected hand at a time):

====================  ============================================================
``w`` / ``s``         +x / −x (forward / back, world frame = pelvis heading)
``a`` / ``d``         +y / −y (left / right)
``r`` / ``f``         +z / −z (up / down)
``1`` / ``2``         select the left / right hand
``0`` or space        offset of the selected hand back to zero (its anchor)
``x``                 re-anchor every hand at its measured palm pose (offsets zero)
``q``                 quit (the daemon holds where the stream stopped: a stale stream ⇒ hold)
====================  ============================================================

Each key moves by ``step_m``; an offset never exceeds ``max_offset_m`` per axis from the anchor,
so a held key cannot drive a target far from where the hand was. Targets are in the ``world``
frame of the published state (gravity-aligned, at the pelvis, its heading), with the anchor's
orientation.
"""

from __future__ import annotations

import math
import select
import sys
import time
from typing import Any, Iterable, Optional, Sequence

HANDS = ("left", "right")
_END = object()
MOVES = {"w": (0, 1.0), "s": (0, -1.0), "a": (1, 1.0), "d": (1, -1.0), "r": (2, 1.0), "f": (2, -1.0)}


def teleop_contract(hands: Sequence[str] = HANDS, force_limit_n: float = 40.0, staleness_s: float = 0.2,
                    contract_id: str = "teleop") -> dict:
    """A stream contract for ``hands``: each hand soft (compliant) horizontally and vertically,
    with the horizontal force under ``force_limit_n`` and the vertical within ±``force_limit_n``."""
    specs = []
    for h in hands:
        specs.append({"name": f"{h}_horizontal", "hand": h,
                      "direction": {"kind": "plane_tangent", "normal": [0.0, 0.0, 1.0], "frame": "world"},
                      "requirement": "compliant", "force_range": [None, force_limit_n], "channels": ["gain"]})
        specs.append({"name": f"{h}_vertical", "hand": h,
                      "direction": {"kind": "plane_normal", "normal": [0.0, 0.0, 1.0], "frame": "world"},
                      "requirement": "compliant", "force_range": [-force_limit_n, force_limit_n], "channels": ["gain"]})
    return {
        "version": 1,
        "id": contract_id,
        "description": f"Keyboard teleoperation of the {' and '.join(hands)} hand(s): targets streamed on "
                       f"reference/<hand>; soft, forces held under {force_limit_n:g} N.",
        "motions": {h: ({"type": "stream", "staleness_s": staleness_s} if h in hands else None) for h in HANDS},
        "specs": specs,
    }


class TeleopError(Exception):
    """The teleop could not start (no state, or the contract was rejected: ``errors`` lists why)."""

    def __init__(self, reason: str, errors: Optional[list] = None):
        self.errors = list(errors or [])
        detail = "; ".join(f"{e.path}: {e.reason}" for e in self.errors)
        super().__init__(reason + (f" ({detail})" if detail else ""))


class Teleop:
    """Stream palm targets moved by keys (see the module docstring). ``client`` is a
    :class:`kpid_client.KpidClient`."""

    def __init__(self, client: Any, hands: Sequence[str] = HANDS, *, step_m: float = 0.01, rate_hz: float = 50.0,
                 max_offset_m: float = 0.25, contract: Optional[dict] = None):
        hands = tuple(hands)
        if not hands or any(h not in HANDS for h in hands):
            raise ValueError(f"hands must be some of {HANDS}, got {hands!r}")
        for name, v in (("step_m", step_m), ("rate_hz", rate_hz), ("max_offset_m", max_offset_m)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        self.client, self.hands = client, hands
        self.step_m, self.rate_hz, self.max_offset_m = float(step_m), float(rate_hz), float(max_offset_m)
        self.contract = contract if contract is not None else teleop_contract(hands)
        self.selected = hands[-1]
        self.anchor_pos: dict[str, list[float]] = {}
        self.anchor_quat: dict[str, list[float]] = {}
        self.offset = {h: [0.0, 0.0, 0.0] for h in hands}
        self.last_state: Optional[dict] = None

    # -- set-up ----------------------------------------------------------------------------------
    def anchor(self, timeout: float = 2.0) -> None:
        """Anchor every hand at its measured palm pose (from the next state); offsets to zero."""
        st = self.client.state(timeout=timeout)
        self.last_state = st
        for h in self.hands:
            hs = st["hands"][h]
            self.anchor_pos[h] = [float(x) for x in hs["palm_pos_m"]]
            self.anchor_quat[h] = [float(x) for x in hs["palm_quat_wxyz"]]
            self.offset[h] = [0.0, 0.0, 0.0]

    def start(self, timeout: float = 2.0) -> None:
        """Anchor the hands, send one target each (so the stream starts where the hands are), then
        submit the teleop contract; raises :class:`TeleopError` if it is rejected."""
        try:
            self.anchor(timeout)
        except Exception as exc:  # noqa: BLE001 - no state: say so plainly
            raise TeleopError(f"no interaction state from the daemon: {exc}") from None
        self.tick()
        reply = self.client.submit(self.contract, timeout=timeout)
        if not reply.accepted:
            raise TeleopError("the daemon rejected the teleop contract", reply.errors)

    # -- input and output -----------------------------------------------------------------------
    def target(self, hand: str) -> list[float]:
        return [a + o for a, o in zip(self.anchor_pos[hand], self.offset[hand])]

    def key(self, ch: str) -> Optional[str]:
        """Apply one key; returns "quit" for ``q``, else None."""
        if ch == "q":
            return "quit"
        if ch in ("1", "2"):
            h = HANDS[int(ch) - 1]
            if h in self.hands:
                self.selected = h
        elif ch in ("0", " "):
            self.offset[self.selected] = [0.0, 0.0, 0.0]
        elif ch == "x":
            self.anchor()
        elif ch in MOVES:
            axis, sign = MOVES[ch]
            o = self.offset[self.selected]
            o[axis] = max(-self.max_offset_m, min(self.max_offset_m, o[axis] + sign * self.step_m))
        return None

    def tick(self) -> None:
        """Send every hand's current target once."""
        for h in self.hands:
            self.client.send_reference(h, self.target(h), self.anchor_quat[h], frame="world")

    def line(self) -> str:
        o = self.offset[self.selected]
        return (f"[{self.selected}] offset x={o[0]:+.3f} y={o[1]:+.3f} z={o[2]:+.3f} m  "
                f"(wasd/rf move, 1/2 hand, 0 zero, x re-anchor, q quit)")

    # -- loops ------------------------------------------------------------------------------------
    def run(self, keys: Optional[Iterable[str]] = None, *, seconds: Optional[float] = None, echo: bool = False) -> None:
        """Stream at ``rate_hz`` until ``q`` (or ``seconds``). ``keys``: an iterable of keys, one
        taken per tick, None for a tick without a key, ending the run when used up (for scripts
        and tests); ``keys=None`` reads the terminal."""
        period = 1.0 / self.rate_hz
        it = iter(keys) if keys is not None else None
        t_end = None if seconds is None else time.monotonic() + seconds
        nxt = time.monotonic()
        with _Terminal(enabled=it is None) as term:
            while t_end is None or time.monotonic() < t_end:
                if it is not None:
                    ch = next(it, _END)
                    if ch is _END:
                        break  # a script's keys are used up
                    chars = [ch]
                else:
                    chars = term.read()
                if any(c == "q" for c in chars if c):
                    break
                for c in chars:
                    if c:
                        self.key(c)
                self.tick()
                if echo:
                    print("\r" + self.line(), end="", file=sys.stderr, flush=True)
                nxt += period
                time.sleep(max(0.0, nxt - time.monotonic()))
        if echo:
            print(file=sys.stderr)


class _Terminal:
    """The terminal in cbreak mode (keys without Enter), restored on exit; non-blocking read."""

    def __init__(self, enabled: bool):
        self.enabled = enabled and sys.stdin.isatty()
        self._saved = None

    def __enter__(self) -> "_Terminal":
        if self.enabled:
            import termios
            import tty

            self._saved = termios.tcgetattr(sys.stdin)
            tty.setcbreak(sys.stdin.fileno())
        return self

    def read(self) -> list[str]:
        if not self.enabled:
            return []
        out = []
        while select.select([sys.stdin], [], [], 0.0)[0]:
            ch = sys.stdin.read(1)
            if not ch:
                break
            out.append(ch)
        return out

    def __exit__(self, *exc: Any) -> None:
        if self._saved is not None:
            import termios

            termios.tcsetattr(sys.stdin, termios.TCSADRAIN, self._saved)
