"""The ``graspbench`` command line: parses arguments and dispatches, nothing more."""

from __future__ import annotations

import argparse
import sys

from graspbench import __version__
from graspbench.sim.camera import DEFAULT_IMAGE_SIZE_PX
from graspbench.sim.objects import ObjectLoadError
from graspbench.sim.objectsets import UnknownObjectSetError


def _objects_list(args: argparse.Namespace) -> int:
    from graspbench.sim.objectsets import object_set

    for spec in object_set(args.set):
        print(spec.name)
    return 0


def _objects_check(args: argparse.Namespace) -> int:
    from graspbench.objects_report import check_report

    return check_report(args.set, seed=args.seed)


def _objects_build(args: argparse.Namespace) -> int:
    from graspbench.sim.build_objects import build_set

    print(build_set(args.set))
    return 0


def _bench(args: argparse.Namespace) -> int:
    from graspbench.bench import bench_sim

    result = bench_sim(objects=args.objects, image_size=args.image_size, attempts=args.attempts)
    for line in result.lines():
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
    parser.add_argument("--debug", action="store_true", help="show the full traceback of an error")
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
        "--objects",
        default="household",
        metavar="SET|DIR",
        help="object set or folder the scenes are drawn from (default: %(default)s)",
    )
    bench.add_argument(
        "--attempts",
        type=_positive(1),
        default=30,
        help="isolated grasp attempts to time (default: %(default)s)",
    )
    bench.set_defaults(handler=_bench)

    objects = commands.add_parser("objects", help="list, check or build object sets")
    actions = objects.add_subparsers(
        dest="action", required=True, metavar="ACTION", parser_class=_Parser
    )
    listing = actions.add_parser("list", help="print the objects of a set, one per line")
    listing.add_argument("set", metavar="SET|DIR", help="set name or object folder")
    listing.set_defaults(handler=_objects_list)
    check = actions.add_parser(
        "check",
        help="drop each object, check it rests and fits, and that an oracle grasp lifts it",
    )
    check.add_argument("set", metavar="SET|DIR", help="set name or object folder")
    check.add_argument("--seed", type=int, default=0, help="drop and sampling seed (default 0)")
    check.set_defaults(handler=_objects_check)
    build = actions.add_parser(
        "build", help="regenerate a shipped set under objects/ (offline; runs CoACD)"
    )
    build.add_argument("set", choices=("household", "adversarial", "train"))
    build.set_defaults(handler=_objects_build)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``graspbench`` console script; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.handler(args)
    except (ObjectLoadError, UnknownObjectSetError) as exc:
        if args.debug:
            raise
        print(f"graspbench: error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # anything unforeseen still ends in one line, not a traceback
        if args.debug:
            raise
        print(
            f"graspbench: error: {type(exc).__name__}: {exc} (--debug shows the traceback)",
            file=sys.stderr,
        )
        return 1


if __name__ == "__main__":
    sys.exit(main())
