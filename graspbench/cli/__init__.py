"""The ``graspbench`` command line: parses arguments and dispatches, nothing more.

Each subcommand lives in its own module of this package with a ``register(commands)``
function that adds its parser and handler.
"""

from __future__ import annotations

import argparse
import signal
import sys

from graspbench import __version__
from graspbench.cli import (
    bench,
    ceiling,
    compare,
    dataset,
    evaluate,
    experiment,
    objects,
    replay,
    report,
    run,
    show,
    train,
)
from graspbench.cli.options import OneLineParser
from graspbench.determinism import reexec_pinned
from graspbench.errors import GraspbenchError

COMMANDS = (
    bench,
    experiment,
    run,
    ceiling,
    report,
    compare,
    dataset,
    train,
    evaluate,
    show,
    replay,
    objects,
)
"""The subcommand modules, in the order ``graspbench --help`` lists them."""


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    parser = OneLineParser(
        prog="graspbench",
        description="Benchmark planar grasp planners in a PyBullet simulation.",
    )
    parser.add_argument("--version", action="version", version=f"graspbench {__version__}")
    parser.add_argument("--debug", action="store_true", help="show the full traceback of an error")
    commands = parser.add_subparsers(
        dest="command", required=True, metavar="COMMAND", parser_class=OneLineParser
    )
    for command in COMMANDS:
        command.register(commands)
    return parser


def _terminate(signum, frame) -> None:
    # A SIGTERM (kill, a job scheduler) takes the Ctrl-C path: worker pools are terminated
    # and what was written stays intact, instead of orphaned workers running on.
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``graspbench`` console script; returns the exit status.

    Run as the console script (``argv`` None), it first re-executes itself with libm's CPU
    dispatch pinned (see :mod:`graspbench.determinism`), so that its tables do not depend
    on the CPU.
    """
    if argv is None:
        reexec_pinned()
    signal.signal(signal.SIGTERM, _terminate)
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    try:
        return args.handler(args)
    except GraspbenchError as exc:
        if args.debug:
            raise
        print(f"graspbench: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        # Commands that write row by row say where their rows are; the others stop here.
        print(
            "graspbench: interrupted; finished rows, shards and runs are kept, "
            "rerunning the command (with --resume where it has one) continues",
            file=sys.stderr,
        )
        return 130
    except Exception as exc:  # anything unforeseen still ends in one line, not a traceback
        if args.debug:
            raise
        print(
            f"graspbench: error: {type(exc).__name__}: {exc} (--debug shows the traceback)",
            file=sys.stderr,
        )
        return 1
