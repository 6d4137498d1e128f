"""``graspbench objects``: list, check or build object sets."""

from __future__ import annotations

import argparse

from graspbench.assets import BUILT_SETS, MASS_RULES, SCALE_RULES
from graspbench.cli.options import OneLineParser, add_workers


def _objects_list(args: argparse.Namespace) -> int:
    from graspbench.assets import HELD_OUT_SETS, IMPORTED_SETS
    from graspbench.sim.objectsets import SET_NAMES, object_set, shipped_set_size

    if args.set is not None:
        for spec in object_set(args.set):
            print(spec.name)
        return 0
    width = max(map(len, SET_NAMES))
    for name in SET_NAMES:
        origin = (
            "imported (objects import)"
            if name in IMPORTED_SETS
            else "held out (moved out of an imported set)"
            if name in HELD_OUT_SETS
            else "built from recipes (objects build)"
            if name in BUILT_SETS
            else "made in code"
        )
        print(f"{name:<{width}}  {shipped_set_size(name):>4} objects  {origin}")
    return 0


def _objects_check(args: argparse.Namespace) -> int:
    from graspbench.assets.report import check_report

    return check_report(args.set, seed=args.seed)


def _objects_build(args: argparse.Namespace) -> int:
    from graspbench.assets.build import build_set

    print(build_set(args.set))
    return 0


def _objects_import(args: argparse.Namespace) -> int:
    from graspbench.assets.importer import ImportSettings, import_set, parse_source_argument

    settings = ImportSettings(
        set_name=args.set,
        scale=args.scale,
        scale_rule=args.scale_rule,
        mass_rule=args.mass_rule,
        friction=args.friction,
        source=args.source,
        licence=args.licence,
        nominal_scale=args.nominal_scale,
        workers=args.workers,
    )
    print(import_set([parse_source_argument(s) for s in args.sources], settings))
    return 0


def register(commands) -> None:
    """Add this command's parser to the ``graspbench`` subcommands."""
    objects = commands.add_parser("objects", help="list, check or build object sets")
    actions = objects.add_subparsers(
        dest="action", required=True, metavar="ACTION", parser_class=OneLineParser
    )
    listing = actions.add_parser(
        "list", help="print the objects of a set, one per line; without SET, every set"
    )
    listing.add_argument(
        "set", nargs="?", metavar="SET|DIR", help="set name or object folder (default: all sets)"
    )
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
    build.add_argument("set", choices=BUILT_SETS)
    build.set_defaults(handler=_objects_build)
    importing = actions.add_parser(
        "import",
        help="turn folders of third-party meshes or URDFs into a set under objects/ "
        "(offline; runs CoACD and the object check)",
    )
    importing.add_argument(
        "sources",
        nargs="+",
        metavar="SRC[=PREFIX][@SCALE]",
        help="source folder; PREFIX goes before its object names (to keep them unique), "
        "SCALE overrides --nominal-scale for its objects",
    )
    importing.add_argument("--set", required=True, help="name of the new set (folder name)")
    importing.add_argument(
        "--scale", type=float, default=1.0, help="factor applied first (0.001 for millimetres)"
    )
    importing.add_argument(
        "--scale-rule",
        choices=SCALE_RULES,
        default="none",
        help="egad: largest oriented extent = the gripper opening, smallest at most 0.8 of it",
    )
    importing.add_argument(
        "--mass-rule",
        choices=MASS_RULES,
        default="source",
        help="source: a URDF's own mass, else from the volume; density: all from the volume",
    )
    importing.add_argument(
        "--friction", type=float, default=None, help="lateral friction (default: the source's)"
    )
    importing.add_argument(
        "--source", default="{file}", help="provenance per row; {file} is the source file name"
    )
    importing.add_argument("--licence", default="unknown", help="licence per row")
    importing.add_argument(
        "--nominal-scale",
        type=float,
        default=1.0,
        help="manifest scale of every object, at which it is checked: the largest scale its "
        "protocols draw (default 1)",
    )
    add_workers(importing, what="decompositions at once")
    importing.set_defaults(handler=_objects_import)
