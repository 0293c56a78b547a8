"""``kpid plot LOG.mcap [LOG2.mcap …] -o DIR``: figures from kpid's MCAP logs.

Per log: the hand path against the nominal and the conditioned reference, one panel per
contract and moving hand (``<stem>_path.png``), stiffness along each spec direction and ρ with
their bounds (``<stem>_theta.png``), the force along each spec direction against its band, one
row per spec with its contract named (``<stem>_bands.png``), and the wrench estimate against
ground truth when the log has it (``<stem>_wrench.png``); every time axis is the run's, with
contract changes and faults marked. A figure the log has no data for is left out and the
command says what is missing (a run that faulted before any contract has no bands figure).
With two or more logs also ``comparison.png``: their hand paths side by side (e.g. KPI and
KPI-fixed on one winch trial).

Exit status: 0 when every log gave at least one figure, 1 otherwise (a log with nothing to draw,
or one that cannot be read).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plot", help="write PNG figures from kpid MCAP logs")
    p.add_argument("logs", nargs="+", help="MCAP log file(s)")
    p.add_argument("-o", "--out", default=".", help="output directory (default: .)")
    p.add_argument("--labels", nargs="*", help="a label per log (default: the file stems)")
    p.set_defaults(run=run)


def plot_files(files: list[str], out: str | Path, label: str, prog: str = "kpid plot") -> tuple[list, bool]:
    """The figures of one log (or a rotated log's parts, in order) into ``out``: prints each figure
    written and, on stderr, what could not be drawn. Returns (the series, whether any figure was
    written)."""
    from kpid.plot.figures import plot_log
    from kpid.plot.series import load_series

    s = load_series(files[0] if len(files) == 1 else files)
    res = plot_log(s, Path(out), label)
    for f in res.written:
        print(f)
    name = Path(files[0]).name
    for why in res.missing:
        print(f"{prog}: {name}: {why}", file=sys.stderr)
    if not res.written:
        print(f"{prog}: {name}: nothing to draw (no /reference, /theta, /adaptation or /wrench_estimate records)",
              file=sys.stderr)
    return s, bool(res.written)


def run(args: argparse.Namespace) -> int:
    from kpid.errors import KpidError
    from kpid.plot.figures import write_comparison

    labels = args.labels or [Path(p).stem for p in args.logs]
    if len(labels) != len(args.logs):
        raise KpidError(f"--labels: give one label per log ({len(args.logs)}), got {len(labels)}")
    loaded, ok = [], True
    for path, label in zip(args.logs, labels):
        s, wrote = plot_files([path], args.out, label)
        ok = ok and wrote
        loaded.append((label, s))
    if len(loaded) > 1:
        comparison = write_comparison(loaded, Path(args.out))
        if comparison is not None:
            print(comparison)
    return 0 if ok else 1
