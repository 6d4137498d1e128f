"""``graspbench report``: runs side by side, each paired with the first."""

from __future__ import annotations

import argparse
from pathlib import Path


def _report(args: argparse.Namespace) -> int:
    from graspbench.protocols.compare import markdown_report

    table = markdown_report(args.runs)
    print(table, end="")
    if args.out:
        args.out.write_text(table)
    return 0


def register(commands) -> None:
    """Add this command's parser to the ``graspbench`` subcommands."""
    report = commands.add_parser("report", help="compare runs in a markdown table")
    report.add_argument("runs", nargs="+", type=Path, metavar="DIR", help="run folders")
    report.add_argument("--out", type=Path, help="also write the table to this file")
    report.set_defaults(handler=_report)
