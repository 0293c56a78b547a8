"""Opening the Zenoh session a client talks through: given endpoints only, no scouting.

A daemon on a robot (``configs/zenoh-robot.json5``) wants TLS with a client certificate; the
client then opens its session from its own Zenoh config file (``zenoh_config=``), whose TLS
certificates (``transport.link.tls``) or user/password (``transport.auth.usrpwd``) apply. Mode,
listening and scouting stay the client's (connect only, no scouting); the endpoints are the
file's ``connect.endpoints`` unless given.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Optional, Union

import zenoh

from kpid_client.errors import ConfigFileError, ConnectError, zenoh_reason

DEFAULT_CONNECT = "tcp/127.0.0.1:7447"
"""Where a kpid daemon with its shipped configuration listens (loopback only)."""

SESSION_MODES = ("client", "peer")
"""Zenoh session modes a client may open."""


def endpoint_list(connect: Union[str, Sequence[str], None]) -> list[str]:
    """``connect`` as a list: one endpoint, a sequence of them, or None (none)."""
    return [connect] if isinstance(connect, str) else list(connect or [])


FILE_KEYS = (
    "transport/link/tls/root_ca_certificate", "transport/link/tls/connect_certificate",
    "transport/link/tls/connect_private_key", "transport/link/tls/listen_certificate",
    "transport/link/tls/listen_private_key", "transport/auth/usrpwd/dictionary_file",
)
"""Keys of a Zenoh config that name files (checked, and resolved relative to the config file)."""


def _get(cfg: zenoh.Config, key: str) -> Any:
    try:
        return json.loads(cfg.get_json(key) or "null")
    except (zenoh.ZError, ValueError):
        return None


def read_config_file(path: Union[str, os.PathLike]) -> zenoh.Config:
    """A client's Zenoh config from the JSON5 file ``path``: the certificate, key and password
    files it names must exist (a relative path is relative to the file); a router's config (the
    daemon's, ``mode: "router"``) is refused. Raises ConfigFileError naming the file and key."""
    p = Path(path).expanduser()
    if not p.is_file():
        raise ConfigFileError(str(p), "", "Zenoh config file not found")
    try:
        cfg = zenoh.Config.from_file(str(p))
    except zenoh.ZError as exc:
        raise ConfigFileError(str(p), "", f"not a valid Zenoh config: {zenoh_reason(exc)}") from None
    if _get(cfg, "mode") == "router":
        raise ConfigFileError(str(p), "mode", "a router's config (the daemon's), not a client's: use the client's own "
                              "config with its certificate")
    for key in FILE_KEYS:
        value = _get(cfg, key)
        if not isinstance(value, str) or not value:
            continue
        f = Path(value).expanduser()
        if not f.is_absolute():
            f = p.resolve().parent / f
        if not f.is_file():
            raise ConfigFileError(str(p), key.replace("/", "."), f"file not found: {f}")
        cfg.insert_json5(key, json.dumps(str(f)))
    return cfg


def config_endpoints(path: Union[str, os.PathLike]) -> list[str]:
    """The ``connect.endpoints`` of a client Zenoh config file (empty when it names none)."""
    eps = _get(read_config_file(path), "connect/endpoints")
    if isinstance(eps, dict):
        eps = eps.get("client") or eps.get("peer") or []
    return [str(e) for e in eps or []]


def session_config(endpoints: Sequence[str], mode: str,
                   zenoh_config: Optional[Union[str, os.PathLike]] = None) -> zenoh.Config:
    """A Zenoh config that connects to ``endpoints`` in ``mode``, listens nowhere, and has
    multicast and gossip scouting off (it only reaches what it is told); on top of the client
    config file ``zenoh_config`` if given (its certificates and credentials apply)."""
    if mode not in SESSION_MODES:
        raise ValueError(f"mode must be 'client' or 'peer', got {mode!r}")
    cfg = zenoh.Config() if zenoh_config is None else read_config_file(zenoh_config)
    cfg.insert_json5("mode", json.dumps(mode))
    cfg.insert_json5("connect/endpoints", json.dumps(list(endpoints)))
    cfg.insert_json5("listen/endpoints", "[]")
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("scouting/gossip/enabled", "false")
    return cfg


def open_session(endpoints: Sequence[str], mode: str,
                 zenoh_config: Optional[Union[str, os.PathLike]] = None) -> zenoh.Session:
    """Open a session (see :func:`session_config`); ConnectError naming the endpoints if it
    fails, ConfigFileError if ``zenoh_config`` is missing or bad."""
    cfg = session_config(endpoints, mode, zenoh_config)
    try:
        return zenoh.open(cfg)
    except zenoh.ZError as exc:
        reason = zenoh_reason(exc)
        if zenoh_config is not None:
            reason += (f" (with {zenoh_config}: is the daemon running, is this certificate signed by its CA, and does"
                       " the endpoint's host match the daemon's certificate?)")
        elif any(e.split("/", 1)[0] in ("tls", "quic") for e in endpoints):
            reason += " (a TLS endpoint: pass zenoh_config= with a client config that holds your certificate)"
        raise ConnectError(endpoints, reason) from None
