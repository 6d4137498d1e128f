"""``graspbench compare``: two runs paired unit by unit, one verdict."""

from __future__ import annotations

import argparse
from pathlib import Path


def _compare(args: argparse.Namespace) -> int:
    from graspbench.protocols.compare import compare_runs

    regressed, lines = compare_runs(
        args.baseline, args.new, exact=args.exact, pairs=[tuple(p) for p in args.pair or ()]
    )
    for line in lines:
        print(line)
    return 1 if regressed else 0


def register(commands) -> None:
    """Add this command's parser to the ``graspbench`` subcommands."""
    compare = commands.add_parser(
        "compare", help="exit 1 if NEW's success or removal rate is significantly lower"
    )
    compare.add_argument("baseline", type=Path, metavar="BASELINE_DIR")
    compare.add_argument("new", type=Path, metavar="NEW_DIR")
    compare.add_argument(
        "--exact",
        action="store_true",
        help="also fail if trials.csv differs outside its timing columns (same-seed reruns)",
    )
    compare.add_argument(
        "--pair",
        nargs=2,
        type=Path,
        action="append",
        metavar=("BASELINE_DIR", "NEW_DIR"),
        help="another pair of runs of the two (e.g. another training seed), repeatable: "
        "every pair's units are pooled into one paired test",
    )
    compare.set_defaults(handler=_compare)
