"""The ``graspbench`` command line: parses arguments and dispatches, nothing more."""

from __future__ import annotations

import argparse
import sys

from graspbench import __version__
from graspbench.sim.camera import DEFAULT_IMAGE_SIZE_PX


def _bench(args: argparse.Namespace) -> int:
    from graspbench.bench import bench_sim

    for line in bench_sim(image_size=args.image_size, attempts=args.attempts).lines():
        print(line)
    return 0


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line and exit status 2."""

    def error(self, message: str):  # noqa: D102
        self.exit(2, f"{self.prog}: error: {message}\n")


def _positive(minimum: int):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"'{text}' is not a whole number") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{value} is below the minimum {minimum}")
        return value

    return parse


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    parser = _Parser(
        prog="graspbench",
        description="Benchmark planar grasp planners in a PyBullet simulation.",
    )
    parser.add_argument("--version", action="version", version=f"graspbench {__version__}")
    commands = parser.add_subparsers(
        dest="command", required=True, metavar="COMMAND", parser_class=_Parser
    )

    bench = commands.add_parser("bench", help="measure simulator speed on this machine")
    bench.add_argument(
        "--image-size",
        type=_positive(2),
        default=DEFAULT_IMAGE_SIZE_PX,
        help="square camera image side in pixels (default: %(default)s)",
    )
    bench.add_argument(
        "--attempts",
        type=_positive(1),
        default=30,
        help="isolated grasp attempts to time (default: %(default)s)",
    )
    bench.set_defaults(handler=_bench)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``graspbench`` console script; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    return args.handler(args)


if __name__ == "__main__":
    sys.exit(main())
