"""The ``kpid`` command line. Each subcommand lives in its own module in kpid.commands."""

from __future__ import annotations

import argparse
import importlib
import sys

from kpid import __version__
from kpid.errors import KpidError

# Subcommand modules, in the order --help lists them. Each has ``add_parser(subparsers)``
# and ``run(args) -> int``.
_COMMANDS = ("run", "model", "eval", "try", "bench", "identify", "plot", "replay", "send", "state", "status", "mode", "teleop", "sim_bridge")

_MODULE = {"try": "try_"}  # "try" is a Python keyword


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser with every subcommand, or with ``only`` that one (its module alone is imported:
    ``kpid status`` must not pay for the simulator's imports that ``kpid run`` needs)."""
    parser = argparse.ArgumentParser(
        prog="kpid",
        description="kpid: a promptable interaction kernel for a humanoid's arms (Unitree G1, MuJoCo).",
    )
    parser.add_argument("--version", action="version", version=f"kpid {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in (only,) if only in _COMMANDS else _COMMANDS:
        module = importlib.import_module(f"kpid.commands.{_MODULE.get(name, name)}")
        module.add_parser(sub)
    return parser


def _command_of(argv: list[str]) -> str | None:
    """The subcommand ``argv`` names (its first word, when that is one), else None."""
    name = argv[0] if argv else None
    return name.replace("-", "_") if name and name.replace("-", "_") in _COMMANDS else None


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(_command_of(argv))
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    try:
        return int(args.run(args) or 0)
    except KpidError as exc:
        print(f"kpid {args.command}: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
