"""``graspbench ceiling``: how many trials of an isolated protocol some grasp can win."""

from __future__ import annotations

import argparse
from pathlib import Path

from graspbench.cli.options import (
    DEFAULT_RUNS,
    add_protocol_arguments,
    add_resume_overwrite,
    add_workers,
    positive,
    protocol_from_args,
    safe_name,
)
from graspbench.protocols.ceiling import DEFAULT_CANDIDATES


def _ceiling(args: argparse.Namespace) -> int:
    from graspbench.protocols.ceiling import measure_ceiling

    protocol = protocol_from_args(args)
    out = args.out or Path(DEFAULT_RUNS) / f"{safe_name(protocol.name)}-ceiling"
    records = measure_ceiling(
        protocol, out, args.candidates, args.workers, resume=args.resume, overwrite=args.overwrite
    )
    solvable = sum(r.solvable for r in records)
    print((out / "per_object.csv").read_text(), end="")
    print(
        f"{solvable}/{len(records)} trials have a grasp that succeeds among "
        f"{args.candidates} candidates; tables written to {out}"
    )
    return 0


def register(commands) -> None:
    """Add this command's parser to the ``graspbench`` subcommands."""
    ceiling = commands.add_parser(
        "ceiling",
        help="how many trials of an isolated protocol some grasp can win (a bound on planners)",
    )
    add_protocol_arguments(ceiling, clutter=False)
    ceiling.add_argument(
        "--candidates",
        type=positive(1),
        default=DEFAULT_CANDIDATES,
        help="candidate grasps executed per trial scene (default: %(default)s)",
    )
    add_workers(ceiling, what="worker processes")
    ceiling.add_argument(
        "--out", type=Path, help=f"output folder (default: {DEFAULT_RUNS}/<protocol>-ceiling)"
    )
    add_resume_overwrite(ceiling, "ceiling")
    ceiling.set_defaults(handler=_ceiling)
