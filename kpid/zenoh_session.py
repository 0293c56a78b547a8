"""Client-side Zenoh sessions for kpid's commands (``kpid send``, ``state``, ``status``, ``mode``).

A command reaches a running daemon by opening a Zenoh session in ``client`` mode (or ``peer``)
that connects to the endpoints the daemon listens on. Those are read from the ``listen``
endpoints of the daemon's Zenoh config file (``[zenoh].config_file`` of the kpid config), with
wildcard hosts mapped to loopback (``tcp/0.0.0.0:7447`` -> ``tcp/127.0.0.1:7447``), and can be
overridden with ``--connect ENDPOINT``. Multicast scouting is always off: a command talks to the
endpoints it is given and nothing else.

``--zenoh-config FILE`` gives the client's own Zenoh config (JSON5): its TLS certificates
(``transport.link.tls``), credentials (``transport.auth.usrpwd``) and endpoints
(``connect.endpoints``), as for ``configs/zenoh-robot.json5``'s clients. kpid still sets the mode
(client), listens nowhere and turns scouting off; ``--connect`` still overrides the endpoints;
when the file names none, the daemon's listen endpoints are used as without it. A missing or bad
file, or a certificate or key file it names that does not exist, is a ConfigError naming both.
Relative certificate paths are taken relative to the config file's directory.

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


# ----------------------------------------------------------------------------- config files

TLS_FILE_KEYS = ("root_ca_certificate", "listen_certificate", "listen_private_key",
                 "connect_certificate", "connect_private_key")
"""The keys of ``transport.link.tls`` that name files."""

USRPWD_FILE_KEYS = ("dictionary_file",)
"""The keys of ``transport.auth.usrpwd`` that name files."""


def _get(zc: Any, key: str) -> Any:
    import zenoh

    try:
        return json.loads(zc.get_json(key) or "null")
    except (zenoh.ZError, ValueError):
        return None


def read_zenoh_config(path: str | Path, role: str = "client") -> Any:
    """The ``zenoh.Config`` of the JSON5 file ``path``, for a ``role`` ("client": a kpid command or
    client; "router": the daemon's gateway), with the files it names checked.

    The certificate and key files of ``transport.link.tls`` and the password dictionary of
    ``transport.auth.usrpwd`` are resolved relative to the file's directory when relative, and
    must exist. A client config must not be a router's (``mode: "router"``: that is the daemon's
    file; a client needs its own certificate). Raises ConfigError naming the file, the key and
    the reason.
    """
    import zenoh

    path = Path(path).expanduser()
    if not path.is_file():
        raise ConfigError(str(path), "", f"Zenoh config file not found{' (it is a directory)' if path.is_dir() else ''}")
    try:
        zc = zenoh.Config.from_file(str(path))
    except zenoh.ZError as exc:
        raise ConfigError(str(path), "", f"not a valid Zenoh config: {_first_line(exc)}") from None
    mode = _get(zc, "mode")
    if role == "client" and mode == "router":
        raise ConfigError(str(path), "mode", "this is a router's Zenoh config (the daemon's), not a client's: give the "
                          "client's own config (tools/make_certs.py --write-client-configs writes one per certificate)",
                          mode)
    for section, keys in (("transport/link/tls", TLS_FILE_KEYS), ("transport/auth/usrpwd", USRPWD_FILE_KEYS)):
        for key in keys:
            value = _get(zc, f"{section}/{key}")
            if not isinstance(value, str) or not value:
                continue
            f = Path(value).expanduser()
            if not f.is_absolute():
                f = path.resolve().parent / f
            if not f.is_file():
                raise ConfigError(str(path), f"{section.replace('/', '.')}.{key}", f"file not found: {f}", value)
            zc.insert_json5(f"{section}/{key}", json.dumps(str(f)))
    return zc


def security_summary(zc: Any) -> str:
    """A few words on how a (router's) Zenoh config guards the daemon, for the start-up banner:
    TLS or not, client certificates, user/password, access control."""
    listen = _endpoint_list(_get(zc, "listen/endpoints"), str(_get(zc, "mode") or "peer"))
    tls = bool(listen) and all(e.split("/", 1)[0] in ("tls", "quic") for e in listen)
    mtls = bool(_get(zc, "transport/link/tls/enable_mtls"))
    usr = bool(_get(zc, "transport/auth/usrpwd/dictionary_file") or _get(zc, "transport/auth/usrpwd/user"))
    acl = bool(_get(zc, "access_control/enabled"))
    parts = []
    if tls:
        parts.append("TLS with client certificates" if mtls else "TLS (no client certificates)")
    if usr:
        parts.append("user/password")
    parts.append(f"access control {'on, default ' + str(_get(zc, 'access_control/default_permission') or 'deny')}"
                 if acl else "no access control")
    if not tls and not usr and not acl:
        return "unauthenticated: no TLS, no access control (any client that reaches it may command the robot)"
    return ", ".join(parts)


# ----------------------------------------------------------------------------- sessions


def client_config(endpoints: Sequence[str], mode: str = "client", zenoh_config: str | Path | None = None) -> Any:
    """A ``zenoh.Config`` in ``mode`` ("client" or "peer") connecting to ``endpoints`` only:
    no listening, multicast and gossip scouting off. With ``zenoh_config`` (a client's JSON5
    file, see :func:`read_zenoh_config`) that file's settings are the base: its TLS certificates
    and credentials apply, its mode, endpoints and scouting are replaced."""
    if mode not in SESSION_MODES:
        raise KpidError(f"session mode must be one of {', '.join(SESSION_MODES)}, got {mode!r}")
    if zenoh_config is None:
        return session_config(mode, connect=endpoints)
    return session_config(mode, connect=endpoints, base=read_zenoh_config(zenoh_config, "client"))


def file_endpoints(zenoh_config: str | Path) -> list[str]:
    """The ``connect.endpoints`` of a client's Zenoh config file (empty when it names none)."""
    return _endpoint_list(_get(read_zenoh_config(zenoh_config, "client"), "connect/endpoints"), "client")


def session_config(mode: str, connect: Sequence[str] = (), listen: Sequence[str] = (), base: Any = None) -> Any:
    """A ``zenoh.Config`` in ``mode`` that connects to ``connect`` and listens on ``listen`` only,
    with multicast and gossip scouting off (on top of the ``zenoh.Config`` ``base`` if given)."""
    import zenoh

    zc = zenoh.Config() if base is None else base
    zc.insert_json5("mode", json.dumps(mode))
    zc.insert_json5("connect/endpoints", json.dumps(list(connect)))
    zc.insert_json5("listen/endpoints", json.dumps(list(listen)))
    zc.insert_json5("scouting/multicast/enabled", "false")
    zc.insert_json5("scouting/gossip/enabled", "false")
    return zc


def open_session(endpoints: Sequence[str], mode: str = "client", key: str = "kpi",
                 zenoh_config: str | Path | None = None) -> Any:
    """Open a Zenoh session to ``endpoints`` (with the client config file ``zenoh_config`` if
    given); raises DaemonUnreachable (naming ``key``) when no endpoint accepts the connection,
    ConfigError when the file is missing or bad."""
    import zenoh

    conf = client_config(endpoints, mode, zenoh_config)
    try:
        return zenoh.open(conf)
    except zenoh.ZError as exc:
        secure = [e for e in endpoints if e.split("/", 1)[0] in ("tls", "quic")]
        if secure and zenoh_config is None:
            hint = ("the daemon listens on TLS: pass --zenoh-config with a client config that holds your certificate "
                    "(README, 'Security: who may command the robot')")
        elif zenoh_config is not None:
            hint = (f"is the daemon running? with {zenoh_config}: is its certificate signed by the daemon's CA, and "
                    "does the endpoint's host name match the daemon's certificate?")
        else:
            hint = "is the daemon running?"
        raise DaemonUnreachable(key, endpoints, f"cannot connect ({hint} zenoh: {_first_line(exc)})") from None


def query(session: Any, key: str, payload: bytes | None, timeout_s: float, endpoints: Sequence[str]) -> bytes:
    """Send a get on ``key`` (with ``payload``) and return the first reply's payload bytes.

    Raises DaemonUnreachable when no reply arrives within ``timeout_s``, BadReply when the
    queryable answers with an error.
    """
    import time

    import zenoh

    t0 = time.monotonic()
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
    raise DaemonUnreachable(key, endpoints, no_reply_reason(time.monotonic() - t0, timeout_s), timeout_s)


def no_reply_reason(waited_s: float, timeout_s: float) -> str:
    """Why a query got no reply. The router ends a query it refuses (its access control denies
    the key to this client) or that nothing serves at once, with no reply and no error; one that
    ran out its timeout met a daemon that did not answer."""
    if waited_s < 0.5 * timeout_s:
        return (f"no reply, the query was ended after {waited_s:.2f} s: nothing serves this key for this client "
                "(no daemon for this robot, or the router's access control refuses this key to your certificate "
                "or user)")
    return "no reply (is the daemon running, for this robot?)"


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
    zenoh_config: str | None = None
    """The client's own Zenoh config file (``--zenoh-config``): certificates, credentials."""

    @property
    def keys(self) -> Keys:
        return Keys.for_robot(self.robot)

    def open(self, key: str | None = None) -> Any:
        """Open the session (see :func:`open_session`)."""
        return open_session(self.endpoints, self.mode, key or self.keys.prefix, self.zenoh_config)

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
    """``--config``, ``--robot``, ``--connect``, ``--zenoh-config`` and ``--timeout``, shared by
    the client commands."""
    p.add_argument("--config", help="kpid configuration TOML (default: configs/sim.toml): robot name and Zenoh endpoints")
    p.add_argument("--robot", help="robot name, the key prefix kpi/<robot> (default: the config's `robot`)")
    p.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help="Zenoh endpoint of the daemon, e.g. tcp/127.0.0.1:7447 (repeatable; default: the --zenoh-config "
        "file's connect endpoints, else the config's listen endpoints)",
    )
    p.add_argument(
        "--zenoh-config",
        metavar="FILE.json5",
        help="this client's Zenoh config: TLS client certificate or user/password for a daemon that requires them "
        "(configs/zenoh-robot.json5; tools/make_certs.py writes one per certificate)",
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
    zenoh_config = getattr(args, "zenoh_config", None)
    if zenoh_config is not None:
        read_zenoh_config(zenoh_config, "client")  # a bad file fails here, naming it, before anything else
        connect = connect or file_endpoints(zenoh_config) or None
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
    return Target(robot=robot, endpoints=endpoints, zenoh_config=None if zenoh_config is None else str(zenoh_config))
