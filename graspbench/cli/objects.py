"""``graspbench objects``: list, check or build object sets."""

from __future__ import annotations

import argparse

from graspbench.cli.options import OneLineParser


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


def register(commands) -> None:
    """Add this command's parser to the ``graspbench`` subcommands."""
    objects = commands.add_parser("objects", help="list, check or build object sets")
    actions = objects.add_subparsers(
        dest="action", required=True, metavar="ACTION", parser_class=OneLineParser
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
