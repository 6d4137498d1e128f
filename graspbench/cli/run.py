"""``graspbench run``: a protocol with a planner, tables written row by row."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from graspbench.cli.options import (
    DEFAULT_RUNS,
    add_executor_arguments,
    add_planner_arguments,
    add_protocol_arguments,
    add_resume_overwrite,
    add_workers,
    executor_of,
    planner_options,
    positive,
    protocol_from_args,
    safe_name,
)
from graspbench.planners.oracle import DEFAULT_CANDIDATES


def _run(args: argparse.Namespace) -> int:
    from graspbench.protocols.runner import RunError, run_protocol

    protocol = protocol_from_args(args)
    options = planner_options(args)
    if args.candidates is not None:
        if args.planner != "oracle":
            raise RunError("--candidates is the oracle's option (--planner oracle)")
        options["candidates"] = args.candidates
    out = args.out or Path(DEFAULT_RUNS) / f"{safe_name(protocol.name)}-{safe_name(args.planner)}"
    try:
        run_protocol(
            protocol,
            args.planner,
            out,
            args.workers,
            args.resume,
            args.overwrite,
            planner_options=options or None,
            executor=executor_of(args),
        )
    except KeyboardInterrupt:
        print(
            f"graspbench: interrupted; the rows so far are in {out}; --resume continues",
            file=sys.stderr,
        )
        return 130
    from graspbench.protocols.tables import format_summary, read_trials, summarise

    print(format_summary(summarise(read_trials(out)), protocol.as_dict()), end="")
    print(f"tables written to {out}")
    return 0


def register(commands) -> None:
    """Add this command's parser to the ``graspbench`` subcommands."""
    from graspbench.planners import planner_names

    run = commands.add_parser(
        "run",
        help="run a protocol with a planner, writing CSV tables",
        description="Run every trial or round of a protocol with a planner; trials.csv is "
        "written row by row, then summary.csv and per_object.csv. The main job: "
        "graspbench run --planner mlgsl --protocol clutter",
    )
    run.add_argument(
        "--planner",
        required=True,
        help=f"planner: {', '.join(planner_names())} (learned: any checkpoint given with "
        "--model, its network read from the file), or package.module:Class",
    )
    add_protocol_arguments(run)
    add_workers(run)
    add_executor_arguments(run)
    run.add_argument("--out", type=Path, help=f"output folder (default: {DEFAULT_RUNS}/...)")
    add_planner_arguments(run)
    run.add_argument(
        "--candidates",
        type=positive(1),
        help="oracle: candidate grasps it may execute per attempt (default: "
        f"{DEFAULT_CANDIDATES}, as graspbench ceiling)",
    )
    add_resume_overwrite(run, "run")
    run.set_defaults(handler=_run)
