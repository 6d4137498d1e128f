"""``graspbench bench``: the simulator, labelling, planning and protocol speed on this machine."""

from __future__ import annotations

import argparse

from graspbench.cli.options import (
    add_workers,
    positive,
)
from graspbench.sim.camera import DEFAULT_IMAGE_SIZE_PX

BENCH_PROTOCOL_WORKERS = (1, 2)
"""Worker counts the benchmark times each protocol with."""


def _bench(args: argparse.Namespace) -> int:
    from graspbench.bench import bench_sim

    result = bench_sim(objects=args.objects, image_size=args.image_size, attempts=args.attempts)
    for line in result.lines():
        print(line)
    if args.label_images:
        from graspbench.bench import bench_labelling

        for line in bench_labelling(args.label_images, args.workers, args.label_scenes).lines():
            print(line)
    for planner in filter(None, args.planners.split(",")):
        from graspbench.bench import bench_planner

        planned = bench_planner(planner, args.plan_calls, args.objects, args.image_size)
        print(*planned.lines(), sep="\n")
    for protocol in filter(None, args.protocols.split(",")):
        from graspbench.bench import bench_protocol

        for workers in BENCH_PROTOCOL_WORKERS:
            timed = bench_protocol(protocol, args.protocol_planner, workers, args.protocol_units)
            print(*timed.lines(), sep="\n")
    return 0


def register(commands) -> None:
    """Add this command's parser to the ``graspbench`` subcommands."""
    bench = commands.add_parser("bench", help="measure simulator speed on this machine")
    bench.add_argument(
        "--image-size",
        type=positive(2),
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
        type=positive(1),
        default=30,
        help="isolated grasp attempts to time (default: %(default)s)",
    )
    bench.add_argument(
        "--label-images",
        type=positive(0),
        default=40,
        help="images of a throw-away dataset to time the labelling on (default: %(default)s; "
        "0 skips)",
    )
    bench.add_argument(
        "--label-scenes",
        choices=("isolated", "clutter"),
        default="isolated",
        help="scene type of the labelling benchmark (default: %(default)s)",
    )
    add_workers(bench, default=2, what="worker processes of the labelling benchmark")
    bench.add_argument(
        "--planners",
        default="random,mlgsl,ggcnn2",
        help="comma-separated planners whose CTPG is timed ('' skips; default: %(default)s)",
    )
    bench.add_argument(
        "--plan-calls",
        type=positive(1),
        default=100,
        help="plan calls timed per planner, one per isolated scene (default: %(default)s)",
    )
    bench.add_argument(
        "--protocols",
        default="isolated-paper,clutter-paper",
        help="comma-separated protocols timed end to end, with 1 and 2 workers ('' skips; "
        "default: %(default)s, the paper-sized ones, to keep the benchmark short)",
    )
    bench.add_argument(
        "--protocol-planner",
        default="random",
        help="planner of the timed protocol runs (default: %(default)s)",
    )
    bench.add_argument(
        "--protocol-units",
        type=positive(1),
        help="override the trials per object (isolated) or rounds (clutter) of the timed "
        "protocols (default: the protocols' own)",
    )
    bench.set_defaults(handler=_bench)
