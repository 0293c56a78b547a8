"""Keyboard teleoperation of the palms through a running kpid daemon (zenoh only, like the rest
of ``kpid_client``).

:class:`Teleop` anchors each hand at its measured palm pose (from one InteractionState),
submits a teleop contract, then streams a palm target per hand at ``rate_hz`` on
``kpi/<robot>/reference/<hand>``: the anchor plus an offset the keys move.

The contract (:func:`teleop_contract`) *tracks* in every translational direction with the
stiffness free to move and the force held in a band (±``force_limit_n``, 10 N by default): in
free space the kernel raises the stiffness to its bound and the hand follows the keys; on contact
the band caps the force, so the kernel lowers the stiffness instead of pushing harder.

Two things the client adds, both measured necessary on the simulated G1 (README, "Teleop"):

- the streamed target moves toward anchor + offset at most ``max_speed_m_s`` (and turns at most
  ``max_turn_rad_s``), so a key press or the ready pose is a glide, not a jump, and the kernel has
  time to soften on contact;
- a slow correction (``correction_1_s``) adds to the target what the palm still lacks of it
  (joint friction and the drivers' transmission losses leave ~1 cm at the stiffness bound), at
  most ``correction_max_m`` per axis, and only while the hand is within ``correction_window_m`` of
  its target with an estimated force under ``free_force_n``: on contact it freezes, so it never
  winds up against what the hand touches. ``correct=False`` sends the plain targets.

Keys (one selected hand at a time):

====================  ============================================================
``w`` / ``s``         +x / −x (forward / back, world frame = pelvis heading)
``a`` / ``d``         +y / −y (left / right)
``r`` / ``f``         +z / −z (up / down)
``1`` / ``2``         select the left / right hand
``h``                 both hands to the ready pose in front of the body (:data:`READY_POSE`:
                      elbows bent, where every direction can move; a hanging arm is straight
                      and cannot go down)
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

from kpid_client.motion import norm, slerp_toward, step_toward

HANDS = ("left", "right")
_END = object()
MOVES = {"w": (0, 1.0), "s": (0, -1.0), "a": (1, 1.0), "d": (1, -1.0), "r": (2, 1.0), "f": (2, -1.0)}

#: The ready pose, world frame: the palms of kpid's default arm posture (the impedance law's
#: null-space posture, kpid.kernel.impedance.DEFAULT_POSTURE_*: shoulders 0.3 rad out, elbows
#: 0.6 rad) on the standing robot; kpid's tests check these numbers against its kinematics.
READY_POSE = {
    "left": ((0.229, 0.249, -0.037), (0.944, 0.1432, 0.2938, 0.0442)),
    "right": ((0.229, -0.249, -0.037), (0.944, -0.1433, 0.2938, -0.0441)),
}

KEYS_HELP = """keys (the selected hand; the line at the bottom shows which):
  w / s   +x / -x  forward / back (world frame: the pelvis' heading)
  a / d   +y / -y  left / right
  r / f   +z / -z  up / down
  1 / 2   select the left / right hand
  h       both hands to the ready pose in front of the body (elbows bent: every direction can move)
  0, spc  the selected hand back to its anchor
  x       re-anchor every hand where it is now
  q       quit (the daemon holds the last target)"""


def teleop_contract(hands: Sequence[str] = HANDS, force_limit_n: float = 10.0, staleness_s: float = 0.2,
                    contract_id: str = "teleop", requirement: str = "tracking") -> dict:
    """A stream contract for ``hands``: per hand, the horizontal plane (force norm under
    ``force_limit_n``) and the vertical (within ±``force_limit_n``), both with the stiffness free
    to move (``gain``). ``requirement`` ``tracking`` follows the targets in free space and softens
    on contact to hold the band; ``compliant`` is soft everywhere (100 N/m: it lags the targets
    by centimetres against the arm's own friction)."""
    if requirement not in ("tracking", "compliant"):
        raise ValueError(f"requirement must be 'tracking' or 'compliant', got {requirement!r}")
    specs = []
    for h in hands:
        specs.append({"name": f"{h}_horizontal", "hand": h,
                      "direction": {"kind": "plane_tangent", "normal": [0.0, 0.0, 1.0], "frame": "world"},
                      "requirement": requirement, "force_range": [None, force_limit_n], "channels": ["gain"]})
        specs.append({"name": f"{h}_vertical", "hand": h,
                      "direction": {"kind": "plane_normal", "normal": [0.0, 0.0, 1.0], "frame": "world"},
                      "requirement": requirement, "force_range": [-force_limit_n, force_limit_n], "channels": ["gain"]})
    how = "tracks the targets in free space and softens on contact" if requirement == "tracking" else "soft"
    return {
        "version": 1,
        "id": contract_id,
        "description": f"Keyboard teleoperation of the {' and '.join(hands)} hand(s): targets streamed on "
                       f"reference/<hand>; {how}, forces held within {force_limit_n:g} N.",
        "motions": {h: ({"type": "stream", "staleness_s": staleness_s} if h in hands else None) for h in HANDS},
        "specs": specs,
    }


class TeleopError(Exception):
    """The teleop could not start (no state, or the contract was rejected: ``errors`` lists why)."""

    def __init__(self, reason: str, errors: Optional[list] = None):
        self.errors = list(errors or [])
        detail = "; ".join(f"{e.path}: {e.reason}" for e in self.errors)
        super().__init__(reason + (f" ({detail})" if detail else ""))


def _positive(name: str, v: Any, allow_zero: bool = False) -> float:
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and (v >= 0 if allow_zero else v > 0)
    if not ok:
        raise ValueError(f"{name} must be a finite number {'>=' if allow_zero else '>'} 0, got {v!r}")
    return float(v)


class Teleop:
    """Stream palm targets moved by keys (see the module docstring). ``client`` is a
    :class:`kpid_client.KpidClient` (or anything with its ``state``, ``submit``,
    ``send_reference`` and, for the correction, ``on_state``)."""

    def __init__(self, client: Any, hands: Sequence[str] = HANDS, *, step_m: float = 0.01, rate_hz: float = 50.0,
                 max_offset_m: float = 0.25, contract: Optional[dict] = None, max_speed_m_s: Optional[float] = 0.1,
                 max_turn_rad_s: float = 0.5, correct: bool = True, correction_1_s: float = 1.0,
                 correction_max_m: float = 0.02, correction_window_m: float = 0.03, free_force_n: float = 6.0):
        hands = tuple(hands)
        if not hands or any(h not in HANDS for h in hands):
            raise ValueError(f"hands must be some of {HANDS}, got {hands!r}")
        self.step_m, self.rate_hz = _positive("step_m", step_m), _positive("rate_hz", rate_hz)
        self.max_offset_m = _positive("max_offset_m", max_offset_m)
        self.max_speed_m_s = None if max_speed_m_s is None else _positive("max_speed_m_s", max_speed_m_s)
        self.max_turn_rad_s = _positive("max_turn_rad_s", max_turn_rad_s)
        self.correction_1_s = _positive("correction_1_s", correction_1_s, allow_zero=True)
        self.correction_max_m = _positive("correction_max_m", correction_max_m, allow_zero=True)
        self.correction_window_m = _positive("correction_window_m", correction_window_m)
        self.free_force_n = _positive("free_force_n", free_force_n)
        self.client, self.hands, self.correct = client, hands, bool(correct)
        self.contract = contract if contract is not None else teleop_contract(hands)
        self.selected = hands[-1]
        self.anchor_pos: dict[str, list[float]] = {}
        self.anchor_quat: dict[str, list[float]] = {}
        self.offset = {h: [0.0, 0.0, 0.0] for h in hands}
        self.correction = {h: [0.0, 0.0, 0.0] for h in hands}
        self.sent_pos: dict[str, list[float]] = {}
        self.sent_quat: dict[str, list[float]] = {}
        self.last_state: Optional[dict] = None
        self._sub = None

    # -- set-up ----------------------------------------------------------------------------------
    def anchor(self, timeout: float = 2.0) -> None:
        """Anchor every hand at its measured palm pose (from the next state); offsets and
        corrections to zero, the streamed target there too."""
        st = self.client.state(timeout=timeout)
        self.last_state = st
        for h in self.hands:
            hs = st["hands"][h]
            self.anchor_pos[h] = [float(x) for x in hs["palm_pos_m"]]
            self.anchor_quat[h] = [float(x) for x in hs["palm_quat_wxyz"]]
            self.offset[h] = [0.0, 0.0, 0.0]
            self.correction[h] = [0.0, 0.0, 0.0]
            self.sent_pos[h] = list(self.anchor_pos[h])
            self.sent_quat[h] = list(self.anchor_quat[h])

    def ready(self) -> None:
        """Anchor every hand at :data:`READY_POSE` (offsets zero); the targets glide there."""
        for h in self.hands:
            pos, quat = READY_POSE[h]
            self.anchor_pos[h], self.anchor_quat[h] = list(pos), list(quat)
            self.offset[h] = [0.0, 0.0, 0.0]
            self.correction[h] = [0.0, 0.0, 0.0]

    def start(self, timeout: float = 2.0) -> None:
        """Anchor the hands, send one target each (so the stream starts where the hands are), then
        submit the teleop contract; raises :class:`TeleopError` if it is rejected."""
        try:
            self.anchor(timeout)
        except Exception as exc:  # noqa: BLE001 - no state: say so plainly
            raise TeleopError(f"no interaction state from the daemon: {exc}") from None
        if self.correct and self._sub is None and hasattr(self.client, "on_state"):
            self._sub = self.client.on_state(self._on_state)
        self.tick()
        reply = self.client.submit(self.contract, timeout=timeout)
        if not reply.accepted:
            raise TeleopError("the daemon rejected the teleop contract", reply.errors)

    def close(self) -> None:
        """End the state subscription of the correction (if any)."""
        if self._sub is not None:
            self._sub.close()
            self._sub = None

    def _on_state(self, st: dict) -> None:
        self.last_state = st

    # -- input and output -----------------------------------------------------------------------
    def goal(self, hand: str) -> list[float]:
        """Where the keys put ``hand``: its anchor plus its offset (world frame) [m]."""
        return [a + o for a, o in zip(self.anchor_pos[hand], self.offset[hand])]

    target = goal  # the name of earlier versions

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
        elif ch == "h":
            self.ready()
        elif ch in MOVES:
            axis, sign = MOVES[ch]
            o = self.offset[self.selected]
            o[axis] = max(-self.max_offset_m, min(self.max_offset_m, o[axis] + sign * self.step_m))
        return None

    def _correct(self, hand: str, goal: list[float], dt: float) -> None:
        st = self.last_state
        hs = (st or {}).get("hands", {}).get(hand) if isinstance(st, dict) else None
        if not hs or "palm_pos_m" not in hs:
            return
        err = [g - p for g, p in zip(goal, hs["palm_pos_m"])]
        force = norm((hs.get("wrench_est_world") or [0.0, 0.0, 0.0])[:3])
        if not (norm(err) < self.correction_window_m and force < self.free_force_n):
            return  # moving far, or touching something: hold the correction as it is
        c, m = self.correction[hand], self.correction_max_m
        for i in range(3):
            c[i] = max(-m, min(m, c[i] + self.correction_1_s * dt * err[i]))

    def tick(self) -> None:
        """Send every hand's current target once (moved toward its goal within the speed limits,
        plus the correction)."""
        dt = 1.0 / self.rate_hz
        for h in self.hands:
            goal = self.goal(h)
            if self.max_speed_m_s is None:
                self.sent_pos[h] = goal
                self.sent_quat[h] = list(self.anchor_quat[h])
            else:
                self.sent_pos[h] = step_toward(self.sent_pos.get(h, goal), goal, self.max_speed_m_s * dt)
                self.sent_quat[h] = slerp_toward(self.sent_quat.get(h, self.anchor_quat[h]), self.anchor_quat[h],
                                                 self.max_turn_rad_s * dt)
            if self.correct and self.sent_pos[h] == goal:
                self._correct(h, goal, dt)
            pos = [p + c for p, c in zip(self.sent_pos[h], self.correction[h])] if self.correct else self.sent_pos[h]
            self.client.send_reference(h, pos, self.sent_quat[h], frame="world")

    def line(self) -> str:
        o = self.offset[self.selected]
        return (f"[{self.selected}] offset x={o[0]:+.3f} y={o[1]:+.3f} z={o[2]:+.3f} m  "
                f"(wasd/rf move, 1/2 hand, h ready, 0 zero, x re-anchor, q quit)")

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
