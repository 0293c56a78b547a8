"""Client-side Zenoh sessions for kpid's commands (``kpid send``, ``state``, ``status``, ``mode``).

A command reaches a running daemon by opening a Zenoh session in ``client`` mode (or ``peer``)
that connects to the endpoints the daemon listens on. Those are read from the ``listen``
endpoints of the daemon's Zenoh config file (``[zenoh].config_file`` of the kpid config), with
wildcard hosts mapped to loopback (``tcp/0.0.0.0:7447`` -> ``tcp/127.0.0.1:7447``), and can be
overridden with ``--connect ENDPOINT``. Multicast scouting is always off: a command talks to the
endpoints it is given and nothing else.

Failures a user can cause (no daemon, nothing answering a query, a reply that is not the
expected message) raise :class:`DaemonUnreachable` / :class:`BadReply`, both :class:`KpidError`
subclasses, whose text names the key and the endpoints so the CLI can print them as they are.
"""

from __future__ import annotations

import argparse
import json
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from kpid.errors import ConfigError, KpidError
from kpid.wire.keys import Keys, check_robot_name

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
"""Where the shipped configuration's daemon listens (loopback only)."""

DEFAULT_TIMEOUT_S = 3.0
"""How long a command waits for a reply by default [s]."""

SESSION_MODES = ("client", "peer")

_WILDCARD_V4 = re.compile(r"^(?P<proto>[a-z0-9+-]+)/0\.0\.0\.0:(?P<port>\d+)(?P<rest>[#?].*)?$")
_WILDCARD_V6 = re.compile(r"^(?P<proto>[a-z0-9+-]+)/\[::\]:(?P<port>\d+)(?P<rest>[#?].*)?$")
_PORT = re.compile(r":(?P<port>\d+)(?:[#?].*)?$")


class DaemonUnreachable(KpidError):
    """No kpid daemon answered: the session could not connect, or nothing replied on ``key``
    within ``timeout_s``."""

    def __init__(self, key: str, endpoints: Sequence[str], reason: str, timeout_s: float | None = None):
        self.key = key
        self.endpoints = list(endpoints)
        self.reason = reason
        self.timeout_s = timeout_s
        within = f" within {timeout_s:g} s" if timeout_s is not None else ""
        super().__init__(
            f"no kpid daemon answering on {key} at {', '.join(self.endpoints) or '(no endpoint)'}{within}: {reason}"
        )


class BadReply(KpidError):
    """A reply arrived on ``key`` but is not what the daemon should send (an error reply, or a
    payload that does not decode as the expected message)."""

    def __init__(self, key: str, reason: str):
        self.key = key
        self.reason = reason
        super().__init__(f"bad reply on {key}: {reason}")


# ----------------------------------------------------------------------------- endpoints


def connectable(endpoint: str) -> str | None:
    """The endpoint a client connects to for a daemon listening on ``endpoint``.

    Wildcard hosts become loopback (``0.0.0.0`` -> ``127.0.0.1``, ``[::]`` -> ``[::1]``); a port
    of 0 (an ephemeral port nobody can know in advance) gives None.
    """
    ep = endpoint.strip()
    m = _PORT.search(ep)
    if m and int(m.group("port")) == 0:
        return None
    m = _WILDCARD_V4.match(ep)
    if m:
        return f"{m.group('proto')}/127.0.0.1:{m.group('port')}{m.group('rest') or ''}"
    m = _WILDCARD_V6.match(ep)
    if m:
        return f"{m.group('proto')}/[::1]:{m.group('port')}{m.group('rest') or ''}"
    return ep


def _endpoint_list(value: Any, mode: str) -> list[str]:
    """``listen/endpoints`` as a list: either a list or a per-mode map (``{router: [...], ...}``)."""
    if isinstance(value, list):
        return [str(v) for v in value]
    if isinstance(value, dict):
        for key in (mode, "router", "peer"):
            if isinstance(value.get(key), list):
                return [str(v) for v in value[key]]
    return []


def listen_endpoints(zenoh_config_file: str | Path) -> list[str]:
    """The endpoints a daemon using ``zenoh_config_file`` (JSON5) listens on, as given there.

    An absent ``listen`` section means Zenoh's default for the file's mode (a router listens
    on ``tcp/[::]:7447``). Raises ConfigError when the file cannot be read.
    """
    import zenoh

    path = Path(zenoh_config_file)
    try:
        zc = zenoh.Config.from_file(str(path))
        mode = json.loads(zc.get_json("mode") or '"peer"') or "peer"
        listen = json.loads(zc.get_json("listen/endpoints") or "null")
    except (zenoh.ZError, ValueError, OSError) as exc:
        raise ConfigError(str(path), "", f"cannot read the Zenoh config: {exc}") from None
    return _endpoint_list(listen, str(mode))


def endpoints_from_config(zenoh_config_file: str | Path) -> list[str]:
    """Where to connect to reach a daemon configured with ``zenoh_config_file``.

    Raises ConfigError when the file lists no endpoint a client can connect to (e.g. only
    ``tcp/127.0.0.1:0``); pass ``--connect`` then.
    """
    eps = [c for c in (connectable(e) for e in listen_endpoints(zenoh_config_file)) if c]
    if not eps:
        raise ConfigError(
            str(zenoh_config_file),
            "listen.endpoints",
            "no endpoint a client can connect to (none, or port 0 only); give one with --connect",
        )
    return eps


# ----------------------------------------------------------------------------- sessions


def client_config(endpoints: Sequence[str], mode: str = "client") -> Any:
    """A ``zenoh.Config`` in ``mode`` ("client" or "peer") connecting to ``endpoints`` only:
    no listening, multicast and gossip scouting off."""
    if mode not in SESSION_MODES:
        raise KpidError(f"session mode must be one of {', '.join(SESSION_MODES)}, got {mode!r}")
    return session_config(mode, connect=endpoints)


def session_config(mode: str, connect: Sequence[str] = (), listen: Sequence[str] = ()) -> Any:
    """A ``zenoh.Config`` in ``mode`` that connects to ``connect`` and listens on ``listen`` only,
    with multicast and gossip scouting off."""
    import zenoh

    zc = zenoh.Config()
    zc.insert_json5("mode", json.dumps(mode))
    zc.insert_json5("connect/endpoints", json.dumps(list(connect)))
    zc.insert_json5("listen/endpoints", json.dumps(list(listen)))
    zc.insert_json5("scouting/multicast/enabled", "false")
    zc.insert_json5("scouting/gossip/enabled", "false")
    return zc


def open_session(endpoints: Sequence[str], mode: str = "client", key: str = "kpi") -> Any:
    """Open a Zenoh session to ``endpoints``; raises DaemonUnreachable (naming ``key``) when no
    endpoint accepts the connection."""
    import zenoh

    try:
        return zenoh.open(client_config(endpoints, mode))
    except zenoh.ZError as exc:
        raise DaemonUnreachable(key, endpoints, f"cannot connect (is the daemon running? zenoh: {_first_line(exc)})") from None


def query(session: Any, key: str, payload: bytes | None, timeout_s: float, endpoints: Sequence[str]) -> bytes:
    """Send a get on ``key`` (with ``payload``) and return the first reply's payload bytes.

    Raises DaemonUnreachable when no reply arrives within ``timeout_s``, BadReply when the
    queryable answers with an error.
    """
    import zenoh

    try:
        replies = session.get(key, payload=payload, timeout=float(timeout_s))
        for reply in replies:
            if reply.ok is not None:
                return reply.ok.payload.to_bytes()
            err = reply.err
            text = err.payload.to_bytes().decode("utf-8", "replace") if err is not None else "unknown error"
            raise BadReply(key, f"the daemon answered with an error: {text}")
    except zenoh.ZError as exc:
        raise DaemonUnreachable(key, endpoints, _first_line(exc), timeout_s) from None
    raise DaemonUnreachable(key, endpoints, "no reply (is the daemon running, for this robot?)", timeout_s)


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    return text.split("  at ")[0].strip()  # zenoh appends the Rust source location


# ----------------------------------------------------------------------------- CLI plumbing


@dataclass(frozen=True)
class Target:
    """Which daemon a command talks to: its robot name (key prefix) and where to connect."""

    robot: str
    endpoints: tuple[str, ...]
    mode: str = "client"

    @property
    def keys(self) -> Keys:
        return Keys.for_robot(self.robot)

    def open(self, key: str | None = None) -> Any:
        """Open the session (see :func:`open_session`)."""
        return open_session(self.endpoints, self.mode, key or self.keys.prefix)

    def request(self, key: str, payload: bytes | None, timeout_s: float, reply_type: type) -> Any:
        """One get on ``key`` in a session of its own, its reply decoded as ``reply_type``.

        Raises DaemonUnreachable (no reply) or BadReply (an error reply, or a payload that is
        not a ``reply_type``)."""
        from kpid.errors import ValidationError
        from kpid.wire import decode

        session = self.open(key)
        try:
            raw = query(session, key, payload, timeout_s, self.endpoints)
        finally:
            session.close()
        try:
            return decode(raw, reply_type)
        except ValidationError as exc:
            raise BadReply(key, f"not a {reply_type.__name__} ({exc})") from None


def positive_seconds(text: str) -> float:
    """argparse type: a duration > 0 [s] (a bad one is a usage error, exit status 2)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number of seconds: {text!r}") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number of seconds > 0, got {text!r}")
    return value


def add_connection_args(p: argparse.ArgumentParser, timeout_help: str | None = None) -> None:
    """``--config``, ``--robot``, ``--connect`` and ``--timeout``, shared by the client commands."""
    p.add_argument("--config", help="kpid configuration TOML (default: configs/sim.toml): robot name and Zenoh endpoints")
    p.add_argument("--robot", help="robot name, the key prefix kpi/<robot> (default: the config's `robot`)")
    p.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help="Zenoh endpoint of the daemon, e.g. tcp/127.0.0.1:7447 (repeatable; default: the config's listen endpoints)",
    )
    p.add_argument(
        "--timeout",
        type=positive_seconds,
        default=DEFAULT_TIMEOUT_S,
        metavar="S",
        help=timeout_help or f"seconds to wait for the daemon's reply (default {DEFAULT_TIMEOUT_S:g})",
    )


def resolve_target(args: argparse.Namespace) -> Target:
    """The daemon a command's arguments name. The config file is read only when it is needed
    (no ``--robot`` or no ``--connect``) or when given with ``--config``."""
    robot = getattr(args, "robot", None)
    connect = getattr(args, "connect", None)
    cfg = None
    if getattr(args, "config", None) or not robot or not connect:
        from kpid.config import load_config

        cfg = load_config(args.config)
    if robot is None:
        robot = cfg.robot
    check_robot_name(robot)
    if connect:
        endpoints = tuple(connect)
    else:
        endpoints = tuple(endpoints_from_config(cfg.zenoh_config_path()))
    return Target(robot=robot, endpoints=endpoints)
