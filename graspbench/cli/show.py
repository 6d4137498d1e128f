"""``graspbench show``: what a planner sees and proposes, as one picture."""

from __future__ import annotations

import argparse
from pathlib import Path

from graspbench.cli.options import (
    add_planner_arguments,
    planner_options,
    positive,
)


def _show(args: argparse.Namespace) -> int:
    from graspbench.visualize import show

    grasps = show(
        args.planner,
        args.objects,
        args.seed,
        args.out,
        scene=args.scene,
        num_objects=args.num_objects,
        image_size=args.image_size,
        planner_options=planner_options(args),
    )
    for rank, grasp in enumerate(grasps[:5], start=1):
        print(
            f"{rank}: u {grasp.u:.1f} px, v {grasp.v:.1f} px, phi {grasp.angle:.3f} rad, "
            f"w {grasp.width:.1f} px, q {grasp.quality:.3f}"
        )
    print(f"picture written to {args.out}")
    return 0


def register(commands) -> None:
    """Add this command's parser to the ``graspbench`` subcommands."""
    show = commands.add_parser(
        "show", help="draw a scene's depth, the planner's Q map and its five best grasps"
    )
    show.add_argument("--planner", required=True, help="planner name or package.module:Class")
    show.add_argument(
        "--objects",
        default="household",
        metavar="SET|DIR",
        help="object set or folder (default: %(default)s)",
    )
    show.add_argument("--seed", type=positive(0), default=0, help="scene seed (default: 0)")
    show.add_argument(
        "--scene",
        choices=("isolated", "pile", "packed"),
        default="isolated",
        help="scene type (default: %(default)s)",
    )
    show.add_argument(
        "--num-objects",
        type=positive(1),
        default=1,
        help="objects in a pile or packed scene (default: 1)",
    )
    show.add_argument("--image-size", type=positive(8), help="camera image side (px)")
    add_planner_arguments(show)
    show.add_argument("--out", type=Path, required=True, help="PNG file to write")
    show.set_defaults(handler=_show)
