"""``kpid teleop``: drive the running daemon's palms from the keyboard.

The hands are anchored where they are, a teleop contract is submitted (both hands on ``stream``
motions, tracking in free space with the force held within ``--force-limit`` N, so the kernel
softens on contact instead of pushing harder), and a palm target per hand is streamed at
``--rate`` Hz: the anchor plus an offset the keys move by ``--step`` metres. It is
:class:`kpid_client.teleop.Teleop` (``clients/``), which ships inside kpid too. ``h`` (or
``--ready`` at the start) brings both hands to a ready pose in front of the body: a hanging arm
is straight and cannot move down. Needs a terminal; ``q`` quits and the daemon holds.
"""

from __future__ import annotations

import argparse
import sys

from kpid.zenoh_session import add_connection_args, resolve_target

#: The keys, as ``kpid teleop --help`` lists them (tests check it against kpid_client.teleop.KEYS_HELP).
KEYS_HELP = """keys (the selected hand; the line at the bottom shows which):
  w / s   +x / -x  forward / back (world frame: the pelvis' heading)
  a / d   +y / -y  left / right
  r / f   +z / -z  up / down
  1 / 2   select the left / right hand
  h       both hands to the ready pose in front of the body (elbows bent: every direction can move)
  0, spc  the selected hand back to its anchor
  x       re-anchor every hand where it is now
  q       quit (the daemon holds the last target)"""


DESCRIPTION = """Drive the running daemon's palms from the keyboard (needs a terminal).

The hands are anchored where they are and a teleop contract is submitted: both hands on stream
motions, tracking in free space, the force held within --force-limit N (the kernel softens on
contact instead of pushing harder). A palm target per hand is then streamed at --rate Hz: the
anchor plus an offset the keys move by --step metres. 'h' (or --ready) first brings both hands
to a ready pose in front of the body: a hanging arm is straight and cannot move down."""


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("teleop", help="drive the palms of the running daemon from the keyboard",
                       description=DESCRIPTION, epilog=KEYS_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_connection_args(p)
    p.add_argument("--hands", nargs="+", default=["left", "right"], choices=["left", "right"],
                   help="hands to drive (default: both; the last one is selected first)")
    p.add_argument("--step", type=_positive, default=0.01, metavar="M", help="metres per key press (default 0.01)")
    p.add_argument("--rate", type=_positive, default=50.0, metavar="HZ", help="target stream rate (default 50 Hz)")
    p.add_argument("--force-limit", type=_positive, default=10.0, metavar="N",
                   help="force band of the contract, ±N along each direction (default 10 N)")
    p.add_argument("--compliant", action="store_true",
                   help="a compliant contract instead (soft everywhere: lags the targets by centimetres)")
    p.add_argument("--no-correct", action="store_true",
                   help="stream the plain targets (no correction of the palm's remaining offset)")
    p.add_argument("--ready", action="store_true", help="first bring both hands to the ready pose (key h)")
    p.add_argument("--contract", metavar="FILE.json", help="submit this contract instead (stream motions for the hands)")
    p.set_defaults(run=run)


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not v > 0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return v


def run(args: argparse.Namespace) -> int:
    import json

    from kpid_client import KpidClient, KpidClientError
    from kpid_client.teleop import Teleop, TeleopError, teleop_contract

    target = resolve_target(args)
    if args.contract:
        from kpid.commands.send import read_input

        contract = json.loads(read_input(args.contract))
    else:
        contract = teleop_contract(args.hands, force_limit_n=args.force_limit,
                                   requirement="compliant" if args.compliant else "tracking")
    try:
        with KpidClient(robot=target.robot, connect=list(target.endpoints), timeout=args.timeout,
                        zenoh_config=target.zenoh_config) as k:
            tele = Teleop(k, args.hands, step_m=args.step, rate_hz=args.rate, contract=contract,
                          correct=not args.no_correct)
            try:
                tele.start(timeout=args.timeout)
            except TeleopError as exc:
                print(f"kpid teleop: {exc}", file=sys.stderr)
                return 1
            print(f"kpid teleop: {', '.join(args.hands)} anchored at the measured palms; contract "
                  f"{tele.contract['id']} accepted\n{KEYS_HELP}", file=sys.stderr)
            if args.ready:
                tele.key("h")
            try:
                tele.run(echo=True)
            finally:
                tele.close()
    except KpidClientError as exc:
        print(f"kpid teleop: {exc} (is the daemon running? start it with `kpid run`)", file=sys.stderr)
        return 1
    return 0
