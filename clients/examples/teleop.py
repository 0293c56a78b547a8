"""Keyboard teleoperation of a running kpid's palms (see kpid_client.teleop for the keys).

Usage: python teleop.py [--connect ENDPOINT] [--robot ROBOT] [--hands left right] [--step 0.01] [--rate 50] [--ready]
(defaults: tcp/127.0.0.1:7447, robot g1, both hands, 1 cm per key, 50 Hz). Needs a terminal.
With kpid installed, `kpid teleop` is the same program.
"""
import argparse
import sys

from kpid_client import KpidClient
from kpid_client.teleop import KEYS_HELP, Teleop, TeleopError

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=KEYS_HELP,
                             formatter_class=argparse.RawDescriptionHelpFormatter)
ap.add_argument("--connect", default="tcp/127.0.0.1:7447")
ap.add_argument("--robot", default="g1")
ap.add_argument("--hands", nargs="+", default=["left", "right"], choices=["left", "right"])
ap.add_argument("--step", type=float, default=0.01, help="metres per key press")
ap.add_argument("--rate", type=float, default=50.0, help="target stream rate [Hz]")
ap.add_argument("--ready", action="store_true", help="first bring both hands to the ready pose (key h)")
args = ap.parse_args()
with KpidClient(robot=args.robot, connect=args.connect) as k:
    tele = Teleop(k, args.hands, step_m=args.step, rate_hz=args.rate)
    try:
        tele.start()
    except TeleopError as exc:
        sys.exit(f"teleop: {exc}")
    print(f"teleop: {', '.join(args.hands)} anchored at the measured palms; contract {tele.contract['id']} accepted",
          file=sys.stderr)
    if args.ready:
        tele.key("h")
    try:
        tele.run(echo=True)
    finally:
        tele.close()
