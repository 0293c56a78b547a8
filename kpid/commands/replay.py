"""``kpid replay LOG.mcap [LOG2.mcap …]``: put a recorded run back on Zenoh (see :mod:`kpid.replay`).

The replay takes the daemon's place: by default it listens where the configured daemon would
(``[zenoh].config_file``, ``tcp/127.0.0.1:7447``), so ``kpid state`` and ``kpid status`` work
against it unchanged; ``--listen ENDPOINT`` puts it elsewhere (e.g. beside a running daemon);
``--zenoh-config FILE`` gives it another router config (e.g. ``configs/zenoh-robot.json5``: TLS,
client certificates, access control).
Several files are the parts of one rotated log, in order. ``--speed`` scales time (2 = twice as
fast, 0 = as fast as possible), ``--loop`` starts again at the end until Ctrl-C. While it plays it
prints a progress line (log time, messages, the replayed mode and contract; every 5 s, or in
place on a terminal); ``--quiet`` prints nothing. ``kpid send`` and ``kpid mode`` against a
replay are answered with a refusal that says it is a replay.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("replay", help="publish a recorded log's state and events on Zenoh, as the daemon did")
    p.add_argument("logs", nargs="+", help="MCAP log file(s) (the parts of one rotated log, in order)")
    p.add_argument("--config", help="kpid configuration TOML (default: configs/sim.toml): robot name and Zenoh config")
    p.add_argument("--robot", help="robot name, the key prefix kpi/<robot> (default: the config's `robot`)")
    p.add_argument("--listen", action="append", metavar="ENDPOINT",
                   help="Zenoh endpoint to listen on (repeatable; default: the config's, where the daemon listens)")
    p.add_argument("--zenoh-config", metavar="FILE.json5",
                   help="the replay's own Zenoh (router) config, e.g. configs/zenoh-robot.json5 for TLS and access "
                        "control (default: the config's [zenoh].config_file, as the daemon)")
    p.add_argument("--speed", type=float, default=1.0, help="time scale (default 1 = as recorded; 0 = as fast as possible)")
    p.add_argument("--loop", action="store_true", help="start again at the end, until Ctrl-C")
    p.add_argument("--quiet", action="store_true", help="no progress or summary line")
    p.set_defaults(run=run)


def router_config(listen: list[str]):
    """A router listening on ``listen`` only, scouting off."""
    from kpid.zenoh_session import session_config

    return session_config("router", listen=listen)


class _Progress:
    """A progress line while the replay plays (a thread: the replay's own loop sleeps between messages)."""

    def __init__(self, rp, robot: str, out):
        import threading

        self.rp, self.robot, self.out = rp, robot, out
        self.tty = hasattr(out, "isatty") and out.isatty()
        self.every = 0.5 if self.tty else 5.0
        self._done = threading.Event()
        self._thread = None
        self._len = 0

    def line(self) -> str:
        st = self.rp.last_state or {}
        c = self.rp.counts
        return (f"kpid replay: t={self.rp.position_s:7.1f}s of the log, {c.get('/interaction_state', 0)} states, "
                f"{c.get('/events', 0)} events on kpi/{self.robot}; mode {st.get('mode', '-')}, "
                f"contract {st.get('contract_id') or '-'}")

    def _run(self) -> None:
        while not self._done.wait(self.every):
            ln = self.line()
            if self.tty:
                print("\r" + ln + " " * max(0, self._len - len(ln)), end="", file=self.out, flush=True)
                self._len = len(ln)
            else:
                print(ln, file=self.out, flush=True)

    def start(self) -> None:
        import threading

        self._done.clear()
        self._thread = threading.Thread(target=self._run, name="kpid-replay-progress", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._done.set()
        if self._thread is not None:
            self._thread.join(2.0)
        if self.tty and self._len:
            print("\r" + " " * self._len + "\r", end="", file=self.out, flush=True)
            self._len = 0


def run(args: argparse.Namespace) -> int:
    import json

    import zenoh

    from kpid.config import load_config
    from kpid.errors import KpidError
    from kpid.replay import Replayer
    from kpid.wire.keys import Keys, check_robot_name

    if not args.speed >= 0.0:
        print("kpid replay: --speed must be >= 0", file=sys.stderr)
        return 2
    for p in args.logs:
        if not Path(p).is_file():
            print(f"kpid replay: no such log file: {p}", file=sys.stderr)
            return 2
    cfg = load_config(args.config)
    robot = check_robot_name(args.robot or cfg.robot)
    from kpid.zenoh_session import read_zenoh_config

    zfile = args.zenoh_config or str(cfg.zenoh_config_path())
    if args.listen and not args.zenoh_config:
        conf = router_config(args.listen)
    else:
        conf = read_zenoh_config(zfile, "router")  # a missing file or certificate: ConfigError naming it
        if args.listen:
            conf.insert_json5("listen/endpoints", json.dumps(list(args.listen)))
    where = ", ".join(args.listen) if args.listen else zfile
    try:
        session = zenoh.open(conf)
    except zenoh.ZError as exc:
        raise KpidError(f"cannot listen ({where}): {exc} — is a daemon running there? use --listen") from None
    rp = Replayer(session, Keys.for_robot(robot), args.logs, speed=args.speed)
    progress = None if args.quiet else _Progress(rp, robot, sys.stderr)
    try:
        while True:
            if progress is not None:
                progress.start()
            try:
                counts = rp.play()
            finally:
                if progress is not None:
                    progress.stop()
            if not args.quiet:
                print(f"kpid replay: published {counts['/interaction_state']} state and {counts['/events']} event "
                      f"messages on kpi/{robot} ({where})", file=sys.stderr, flush=True)
            if not args.loop or sum(counts.values()) == 0:
                break
    except KeyboardInterrupt:
        pass
    finally:
        rp.close()
        session.close()
    return 0
