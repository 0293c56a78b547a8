"""``kpid state``: watch the daemon's interaction state (``kpi/<robot>/state``, 100 Hz).

One compact line per InteractionState::

    sim t=5.231s active winch-1 s=3.10s 26% adapt=ok | right p=(0.350,-0.200,0.050)m |F|=1.9N rho=1.00
      | crank_tangent 15.3N k=528 ok | crank_radial_axial 7.9N [-,25] k=410 ok | ...
    sim t=1.020s hold - | left p=(0.231,0.252,0.061)m |F|=0.4N k=300N/m | right p=(0.231,-0.252,0.061)m |F|=0.6N k=300N/m

(on one line): the time, labelled with its clock (``sim t``: the simulator's time, from the
daemon's status, refreshed every few seconds; ``t``: seconds since the daemon started, on a
real robot), mode, contract, phase and progress; per active hand (every hand when none is
active: hold, idle, fault) the measured palm position [m], the estimated force norm |F| [N]
and the rate factor rho, or for a hand that is not moving its translational stiffness ``k``
[N/m] (one number when the same along x, y, z); per spec the force along its direction [N, or
Nm for rotational specs] against its range, the stiffness along the spec's world direction
``k`` [N/m or Nm/rad], and ``ok`` when the range is held (``OUT`` when not, ``!`` when
unattainable). An active hand without specs shows its stiffness diagonal.
``--json`` prints each message as one JSON line instead. ``--count N`` stops after N; no state
for ``--timeout`` seconds is an error (exit status 1).
"""

from __future__ import annotations

import argparse
import json
import math
import queue
import sys
import time

from kpid.zenoh_session import DaemonUnreachable, add_connection_args, resolve_target


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("state", help="print the daemon's interaction state as it is published")
    add_connection_args(p, timeout_help="seconds without any state before giving up (default 3)")
    p.add_argument("--json", action="store_true", help="print each InteractionState as one JSON line")
    p.add_argument("--count", type=_count, metavar="N", help="stop after N states (default: run until Ctrl-C)")
    p.set_defaults(run=run)


def _count(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {n}")
    return n


def _num(x: float, fmt: str) -> str:
    return format(x, fmt) if x is not None and math.isfinite(x) else "nan"


def _vec(v, fmt: str = ".3f") -> str:
    return "(" + ",".join(_num(x, fmt) for x in v) + ")"


def _k_along(stiffness: list[float], direction, rotational: bool) -> float | None:
    """d^T K d for the translational (or rotational) 3x3 block of a row-major 6x6 stiffness."""
    if direction is None or len(stiffness) != 36:
        return None
    o = 3 if rotational else 0
    return sum(direction[i] * stiffness[(o + i) * 6 + o + j] * direction[j] for i in range(3) for j in range(3))


def _band(lo: float | None, hi: float | None) -> str:
    if lo is None and hi is None:
        return ""
    f = lambda b: "-" if b is None else f"{b:g}"  # noqa: E731
    return f" [{f(lo)},{f(hi)}]"


class Clock:
    """Which clock a state's time is shown on: the simulator's (``sim t``, its time 0 at the
    simulator's reset), or the daemon's (``t``, 0 at its start). Built from a Status
    (:meth:`from_status`); without one, kpid's monotonic clock as published (``host t``)."""

    def __init__(self, label: str = "host t", offset_ns: int = 0):
        self.label, self.offset_ns = label, int(offset_ns)

    @classmethod
    def from_status(cls, st, latest_t_ns: int | None = None) -> "Clock":
        b = st.backend_info or {}
        t0, lag = b.get("sim_t0_ns"), b.get("realtime_lag_ms")
        if isinstance(t0, int) and isinstance(lag, (int, float)):  # sim time = monotonic - t0 - lag
            return cls("sim t", t0 + int(lag * 1e6))
        if latest_t_ns is not None:  # the daemon's time: uptime at (about) the newest state
            return cls("t", latest_t_ns - int(st.uptime_s * 1e9))
        return cls()

    def seconds(self, t_ns: int) -> float:
        return (t_ns - self.offset_ns) * 1e-9


def _k_trans(diag) -> str:
    k = [float(x) for x in diag[:3]]
    if max(k) - min(k) <= 1e-6 * max(1.0, abs(max(k))):
        return f"{_num(k[0], '.4g')}N/m"
    return _vec(k, ".4g") + "N/m"


def format_state(st, clock: Clock | None = None) -> str:
    """One human line for an InteractionState (see the module docstring)."""
    clock = clock or Clock()
    head = f"{clock.label}={clock.seconds(st.t_ns):.3f}s {st.mode} {st.contract_id or '-'}"
    if st.contract_id:
        head += f" s={st.phase_s:.2f}s {st.progress * 100:.0f}%"
    if st.adaptation.status != "idle":
        head += f" adapt={st.adaptation.status}"
    parts = [head]
    any_active = any(getattr(st.hands, hand).active for hand in ("left", "right"))
    for hand in ("left", "right"):
        h = getattr(st.hands, hand)
        if any_active and not h.active:
            continue
        force = math.sqrt(sum(x * x for x in h.wrench_est_world[:3]))
        part = f"{hand} p={_vec(h.palm_pos_m)}m |F|={_num(force, '.1f')}N"
        if not h.active:  # holding (or damped): where the palm is, what it feels, how stiff it is held
            part += f" k={_k_trans(h.stiffness_diag)}"
        else:
            part += f" rho={_num(h.rho, '.2f')}"
            if not any(s.hand == hand for s in st.specs):
                part += " k=diag" + _vec(h.stiffness_diag, ".4g")
        parts.append(part)
    for s in st.specs:
        rot = s.space == "rotational"
        name = s.name or f"spec{s.index}"
        unit = "Nm" if rot else "N"
        text = f"{name} {_num(s.force_measured, '.1f')}{unit}{_band(s.f_min, s.f_max)}"
        k = _k_along(getattr(st.hands, s.hand).stiffness, s.direction_world, rot)
        if k is not None:
            text += f" k={_num(k, '.4g')}"
        text += " ok" if s.band_held else " OUT"
        if s.unattainable:
            text += " !"
        parts.append(text)
    return " | ".join(parts)


CLOCK_REFRESH_S = 2.0


def _clock(session, target, timeout: float, latest_t_ns: int, old: Clock | None) -> Clock:
    """The clock to label times with, from the daemon's status over ``session`` (the old one, or the
    host clock, when the status does not answer)."""
    from kpid.wire import Status, decode
    from kpid.zenoh_session import query

    try:
        raw = query(session, target.keys.status, None, min(timeout, 1.0), target.endpoints)
        return Clock.from_status(decode(raw, Status), latest_t_ns)
    except Exception:  # noqa: BLE001 - a label is not worth failing for
        return old or Clock()


def _json_line(raw: bytes) -> str:
    text = raw.decode("utf-8", "replace")
    return json.dumps(json.loads(text), separators=(",", ":")) if "\n" in text else text


def run(args: argparse.Namespace) -> int:
    from kpid.errors import ValidationError
    from kpid.wire import InteractionState, decode

    target = resolve_target(args)
    key = target.keys.state
    session = target.open(key)
    inbox: queue.Queue[bytes] = queue.Queue(maxsize=1000)

    def on_sample(sample) -> None:
        try:
            inbox.put_nowait(sample.payload.to_bytes())
        except queue.Full:  # the printer fell behind: drop
            pass

    printed = skipped = 0
    clock, clock_at = None, 0.0
    try:
        sub = session.declare_subscriber(key, on_sample)
        try:
            while args.count is None or printed < args.count:
                try:
                    raw = inbox.get(timeout=args.timeout)
                except queue.Empty:
                    what = "no state" if printed == 0 else "no further state"
                    raise DaemonUnreachable(key, target.endpoints, what, args.timeout) from None
                try:
                    st = decode(raw, InteractionState)
                except ValidationError as exc:
                    skipped += 1
                    if skipped == 1 or skipped % 100 == 0:  # warn, but not 100 times a second
                        print(f"kpid state: skipped {skipped} message(s) that are not InteractionStates: {exc}", file=sys.stderr)
                    continue
                if not args.json:
                    now = time.monotonic()
                    if clock is None or now - clock_at > CLOCK_REFRESH_S:  # the simulator's lag moves: refresh
                        clock, clock_at = _clock(session, target, args.timeout, st.t_ns, clock), now
                print(_json_line(raw) if args.json else format_state(st, clock), flush=True)
                printed += 1
        finally:
            sub.undeclare()
    except BrokenPipeError:  # e.g. `kpid state | head`
        _silence_stdout()
    finally:
        session.close()
    return 0


def _silence_stdout() -> None:
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except OSError:
        pass
