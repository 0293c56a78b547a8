"""``kpid status``: ask the running daemon how it is (``kpi/<robot>/status``) and print a table:
mode, robot, backend, model, contract, uptime, log file, the hottest arm motor (and the hottest
motors of all) against the warning level, per loop the target and measured rate [Hz], deadline
misses, stalls, step cost p50/p99/max, wake-up lateness p99 and slack p1/min [µs], and versions; every
column names its unit (counts have none). ``--json`` prints the Status
message instead. Exit status 0 = answered, 1 = no daemon answering.

On the real G1 (and ``kpid sim-bridge``) also what a bring-up checks first (:func:`g1_rows`): who
drives the motors (the robot's MotionSwitcher mode), the robot's variant (``mode_machine``) against
the model's, how states arrive (fresh ones, repeated ticks, XCDR1/XCDR2, refused), the raw motor
codes now and since start, and the hottest winding and casing of all 29 motors.
"""

from __future__ import annotations

import argparse

from kpid.zenoh_session import add_connection_args, resolve_target


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("status", help="print the running daemon's mode, loops, timing and versions")
    add_connection_args(p)
    p.add_argument("--json", action="store_true", help="print the Status message as JSON")
    p.set_defaults(run=run)


def _uptime(s: float) -> str:
    if s < 120:
        return f"{s:.1f} s"
    m, sec = divmod(int(s), 60)
    h, m = divmod(m, 60)
    return f"{h}:{m:02d}:{sec:02d} ({s:.0f} s)"


def _backend_detail(info: dict) -> str:
    """A short summary of the backend's own report (real G1: dry run, mode, phase, faults, drops)."""
    if not info:
        return ""
    parts = []
    if "dry_run" in info:
        parts.append("DRY RUN (sends nothing)" if info["dry_run"] else "live")
    for key, label in (("mode", ""), ("phase", "phase "), ("blend_weight", "weight "), ("states", "states "),
                       ("states_bad_crc", "bad CRC "), ("sim_time_s", "sim t "), ("realtime_lag_ms", "lag ms ")):
        v = info.get(key)
        if v is not None:
            parts.append(f"{label}{v:.2f}" if isinstance(v, float) else f"{label}{v}")
    if info.get("waiting_for"):  # the simulator holds its physics for a loop that fell behind
        parts.append(f"waiting for the {info['waiting_for']} loop")
    if isinstance(info.get("held_s"), (int, float)) and info["held_s"] > 0:
        parts.append(f"held {info['held_s']:.2f} s in all")
    if info.get("fault_code"):
        parts.append(f"STOPPED: {info['fault_code']}: {info.get('fault_reason') or ''}")
    return " (" + ", ".join(parts) + ")" if parts else ""


def g1_rows(info: dict) -> list[tuple[str, str]]:
    """The G1 backend's bring-up rows (none for another backend)."""
    if "motion_switcher" not in info:
        return []
    g = info.get
    if g("motion_switcher") == "off":
        motion = "unchecked ([g1] motion_switcher = off)"
    elif g("motion_mode") is None:
        motion = f"NO ANSWER from MotionSwitcher (start: {g('motion_start')}, unanswered {g('motion_unanswered')})"
    else:
        name = g("motion_mode")
        motion = (f"{name!r} (form {g('motion_form')!r})" if name else "RELEASED (no built-in controller)") + \
            f", start check: {g('motion_start')}"
    variant = "-" if g("mode_machine") is None else f"mode_machine {g('mode_machine_text')}; model: {g('model_mode_machines')}"
    refused = g("states_refused") or "none"
    states = (f"fresh {g('seq')}, tick repeats {g('tick_repeats')}, identical {g('states_identical')}, "
              f"XCDR1 {g('states_xcdr1')} / XCDR2 {g('states_xcdr2')}, refused {refused}")
    hot = ", ".join(f"{k} {v}" for k, v in (("winding", g("hottest_winding")), ("casing", g("hottest_casing"))) if v) or "-"
    return [
        ("motion", motion),
        ("variant", variant),
        ("states", states),
        ("codes", g("motor_codes") or "none"),
        ("codes all", (g("motor_codes_seen") or "none") + f" (since start; fault mask {g('motor_fault_mask')})"),
        ("hottest", hot),
        ("on fault", str(g("on_fault"))),
    ]


def _temperatures(st) -> str:
    """``right_elbow (25) 71.0 °C (warning at 90 °C); hottest: …`` or ``-`` when none is known."""
    hot = st.hottest_arm_motor
    if hot is None:
        return "-"
    txt = f"{hot.motor} ({hot.index}) {hot.temperature_c:.1f} °C"
    warn = st.motor_temp_warn_c
    if warn is not None:
        txt += f" (WARNING: at or above {warn:g} °C)" if hot.temperature_c >= warn else f" (warning at {warn:g} °C)"
    others = [m for m in st.hottest_motors if m.index != hot.index]
    if others and others[0].temperature_c > hot.temperature_c:
        txt += "; hottest: " + ", ".join(f"{m.motor} {m.temperature_c:.1f} °C" for m in st.hottest_motors)
    return txt


def _streams(st) -> str:
    """Streamed targets per hand: accepted, dropped (out of order, stale, future), step-limited."""
    parts = [f"{h} {c.accepted} accepted, dropped {c.out_of_order} out of order / {c.stale} stale / "
             f"{c.future} future, {c.limited} step-limited" for h, c in sorted(st.streams.items())]
    if st.references_invalid:
        parts.append(f"{st.references_invalid} invalid")
    return "; ".join(parts)


def format_status(st) -> str:
    """The Status as a readable table."""
    rows = [
        ("mode", st.mode),
        ("robot", st.robot),
        ("backend", st.backend + _backend_detail(st.backend_info)),
        ("model", st.model_path),
        ("contract", st.contract_id or "-"),
        ("uptime", _uptime(st.uptime_s)),
        ("log file", st.log_file or "-"),
        ("arm temp", _temperatures(st)),
        *([("streams", _streams(st))] if getattr(st, "streams", None) or getattr(st, "references_invalid", 0) else []),
        *g1_rows(st.backend_info or {}),
    ]
    lines = [f"{k:<10}{v}" for k, v in rows]
    if st.loops:
        w = max(10, *(len(n) + 2 for n in st.loops))
        lines.append("")
        lines.append(
            f"{'loop':<{w}}{'target Hz':>10}{'actual Hz':>11}{'ticks':>10}{'misses':>8}{'stalls':>8}"
            f"{'p50 µs':>9}{'p99 µs':>9}{'max µs':>9}{'late p99 µs':>13}{'slack p1 µs':>13}{'slack min µs':>14}"
        )
        for name, lp in st.loops.items():
            c = lp.step_cost
            lines.append(
                f"{name:<{w}}{lp.target_rate_hz:>10.1f}{lp.rate_hz:>11.1f}{lp.ticks:>10d}{lp.deadline_misses:>8d}"
                f"{lp.stalls:>8d}{c.p50_us:>9.0f}{c.p99_us:>9.0f}{c.max_us:>9.0f}{lp.lateness_p99_us:>13.0f}"
                f"{lp.slack.p1_us:>13.0f}{lp.slack.min_us:>14.0f}"
            )
    if st.versions:
        lines.append("")
        lines.append("versions  " + ", ".join(f"{k} {v}" for k, v in st.versions.items()))
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from kpid.wire import Status, encode

    target = resolve_target(args)
    st = target.request(target.keys.status, None, args.timeout, Status)
    print(encode(st).decode() if args.json else format_status(st))
    return 0
