"""``kpid sim-bridge``: the simulated G1 behind the real robot's DDS interface.

Runs the MuJoCo G1 of ``--config`` (its ``[sim]`` section: physics, link, non-idealities, stand-in
tracker for the legs) in real time and speaks the G1's ``unitree_hg`` topics on DDS domain
``--domain`` (default 1, the simulation convention) over ``--interface`` (default ``lo``):
``rt/lowstate`` out at the link rate with CRC and ``mode_machine`` 5; ``rt/arm_sdk`` and
``rt/lowcmd`` in (CRC checked; bad ones ignored and counted). See :mod:`kpid.backend.g1.bridge`.
kpid's G1 backend (``backend = "g1"`` with ``g1.domain_id = 1``, ``g1.interface = "lo"``) can then
run against it. Prints one JSON line with its counters when it ends (``--duration`` or Ctrl-C / SIGTERM).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sim-bridge", help="run the simulated G1 behind the robot's DDS interface (rt/lowstate, rt/lowcmd, rt/arm_sdk)")
    p.add_argument("--config", metavar="FILE", help="configuration file (default: configs/sim.toml)")
    p.add_argument("--domain", type=int, default=1, metavar="N", help="DDS domain id (default 1)")
    p.add_argument("--interface", default="lo", metavar="IF", help="network interface (default lo; '' = DDS default)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds (default: until Ctrl-C)")
    p.add_argument("--no-crc-check", action="store_true", help="accept LowCmd_ with a wrong CRC (the robot does not)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from kpid.backend.g1.bridge import SimBridge
    from kpid.config import load_config

    cfg = load_config(args.config)
    stop = {"flag": False}

    def _term(signum, frame):  # noqa: ARG001
        stop["flag"] = True

    signal.signal(signal.SIGTERM, _term)
    bridge = SimBridge(cfg, domain_id=args.domain, interface=args.interface, check_cmd_crc=not args.no_crc_check)
    print(json.dumps({"ready": True, "domain": args.domain, "interface": args.interface}), flush=True)
    try:
        out = bridge.run(args.duration, should_stop=lambda: stop["flag"])
    except KeyboardInterrupt:
        out = bridge.stats()
    finally:
        bridge.close()
    print(json.dumps(out), flush=True)
    sys.stdout.flush()
    return 0
