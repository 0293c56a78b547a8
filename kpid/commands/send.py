"""``kpid send``: submit a contract (JSON file or stdin) to the running daemon.

The contract is validated locally first, with the same checks the daemon runs (the speed and
wrench limits of the ``[safety]`` table of ``--config``, or of the default config file, or, when
there is no config file, kpid's default limits, which it says on stderr), so a rejection lists
every problem without contacting the daemon (``--no-local-check`` skips this). Then the file's bytes are sent as a get on ``kpi/<robot>/contract/submit`` and the
daemon's SubmitReply is printed: ``accepted <id>``, or ``rejected:`` and one
``  <path>: <reason>`` line per problem. Exit status 0 = accepted, 1 = rejected or no reply.
"""

from __future__ import annotations

import argparse
import sys

from kpid.zenoh_session import add_connection_args, resolve_target


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("send", help="validate a contract and submit it to the running daemon")
    p.add_argument("file", metavar="FILE.json", help="contract JSON file, or - to read it from stdin")
    add_connection_args(p)
    p.add_argument("--json", action="store_true", help="print the SubmitReply as JSON instead of text")
    p.add_argument(
        "--no-local-check", action="store_true", help="send without validating locally first (the daemon still validates)"
    )
    p.set_defaults(run=run)


def read_input(path: str) -> bytes:
    """The bytes of ``path``, or of stdin for ``-``. Raises KpidError when it cannot be read."""
    from kpid.errors import KpidError

    if path == "-":
        return sys.stdin.buffer.read()
    try:
        with open(path, "rb") as fh:
            return fh.read()
    except OSError as exc:
        raise KpidError(f"cannot read {path}: {exc.strerror or exc}") from None


def print_reply(reply, as_json: bool, header: str = "rejected:") -> None:
    """Print a SubmitReply as text (``accepted <id>`` / ``rejected:`` + problems) or JSON."""
    from kpid.wire import encode

    if as_json:
        print(encode(reply).decode())
        return
    if reply.accepted:
        print(f"accepted {reply.id}")
        return
    print(header)
    for e in reply.errors:
        print(f"  {e.path}: {e.reason}")


def local_safety(config: str | None):
    """The ``[safety]`` table the local check uses and how it was found: ``config``'s (an error
    when that file cannot be read), else the default config file's, else, when there is none
    (a client installed without kpid's configs), kpid's default limits. Returns ``(safety,
    note)``; ``note`` is None when a config file gave the limits."""
    from kpid.config import load_config
    from kpid.errors import ConfigError, KpidError, MissingFileError
    from kpid.kernel.safety_params import SafetyParams

    if config:
        return load_config(config).safety, None
    try:
        return load_config().safety, None
    except KpidError as exc:  # no config file, or no shipped configs folder at all
        if isinstance(exc, ConfigError) and not isinstance(exc, MissingFileError):
            raise
        s = SafetyParams()
        return s, (f"no kpid config file ({exc}): checked locally with the default "
                   f"[safety] limits (max_palm_speed_m_s {s.max_palm_speed_m_s:g} m/s, max_wrench_n "
                   f"{s.max_wrench_n:g} N); the daemon checks against its own")


def run(args: argparse.Namespace) -> int:
    from kpid.wire import SubmitReply, accept_contract

    data = read_input(args.file)
    if not args.no_local_check:
        safety, note = local_safety(getattr(args, "config", None))
        if note:
            print(f"kpid send: {note}", file=sys.stderr)
        _contract, local = accept_contract(data, safety)
        if not local.accepted:
            how = "checked locally with the default [safety] limits" if note else "checked locally"
            print_reply(local, args.json, header=f"rejected ({how}, not sent):")
            return 1
    target = resolve_target(args)
    reply = target.request(target.keys.contract_submit, data, args.timeout, SubmitReply)
    print_reply(reply, args.json)
    return 0 if reply.accepted else 1
