"""``graspbench bench``: the simulator, labelling, planning and protocol speed on this machine."""

from __future__ import annotations

import argparse
from pathlib import Path

from graspbench.cli.options import add_workers, names, planner_specs, positive, solver_residual
from graspbench.sim.camera import DEFAULT_IMAGE_SIZE_PX
from graspbench.sim.world import SOLVER_RESIDUAL_M_S

BENCH_PROTOCOL_WORKERS = (1, 2)
"""Worker counts the benchmark times each protocol with."""
DEFAULT_BENCH_PLANNERS = "random,mlgsl,mlgsl:channels_last=true,ggcnn2,ggcnn2:channels_last=true"
"""The shipped planners, the learned ones in their checkpoints' layout and channels-last."""


def _bench(args: argparse.Namespace) -> int:
    from graspbench import bench
    from graspbench.planners import planner_factory

    baseline = bench.load_bench_report(args.baseline) if args.baseline else None
    for name, _ in args.planners:  # an unknown planner fails now, not after the other figures
        planner_factory(name)
    figures: list[bench.Figure] = []

    def report(result) -> None:
        print(*result.lines(), sep="\n", flush=True)
        figures.extend(result.figures())

    report(bench.bench_cpu())
    residual = args.solver_residual or SOLVER_RESIDUAL_M_S
    report(bench.bench_sim(args.objects, args.image_size, args.attempts, residual))
    if args.label_images:
        report(
            bench.bench_labelling(
                args.label_images, args.workers, args.label_scenes, solver_residual=residual
            )
        )
    for name, options in args.planners:
        report(
            bench.bench_planner(
                name, args.plan_calls, args.objects, args.image_size, options=options
            )
        )
    if args.train_steps:
        for arch, loss, k in bench.TRAINING_BENCH_RUNS:
            for channels_last in (False, True):
                report(
                    bench.bench_training(
                        arch, loss, k, channels_last, steps=args.train_steps,
                        image_size=args.image_size,
                    )
                )  # fmt: skip
    for protocol in names(args.protocols):
        for workers in BENCH_PROTOCOL_WORKERS:
            report(
                bench.bench_protocol(
                    protocol, args.protocol_planner, workers, args.protocol_units,
                    args.solver_residual,
                )
            )  # fmt: skip
    if args.json:
        settings = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}
        settings.pop("handler", None)
        bench.save_bench_report(args.json, figures, settings)
        print(f"figures written to {args.json}")
    if baseline is not None:
        print(*bench.baseline_lines(figures, baseline), sep="\n")
    return 0


def register(commands) -> None:
    """Add this command's parser to the ``graspbench`` subcommands."""
    bench = commands.add_parser(
        "bench", help="measure simulation, labelling, planning and training speed on this machine"
    )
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
        type=planner_specs,
        default=DEFAULT_BENCH_PLANNERS,
        help="comma-separated planners whose CTPG is timed, each NAME or "
        "NAME:KEY=VALUE[:KEY=VALUE] with constructor options; NAME may be "
        "package.module:ClassName ('' skips; default: %(default)s)",
    )
    bench.add_argument(
        "--plan-calls",
        type=positive(1),
        default=100,
        help="plan calls timed per planner, one per isolated scene (default: %(default)s)",
    )
    bench.add_argument(
        "--solver-residual",
        type=solver_residual,
        metavar="M_S",
        help="time the physics, the attempts, the labelling and the protocols with this solver "
        "threshold "
        "(m/s; default: PyBullet's 1e-7, the protocols' own)",
    )
    bench.add_argument(
        "--train-steps",
        type=positive(0),
        default=5,
        help="optimiser steps timed per network and memory layout, after two untimed ones "
        "(default: %(default)s; 0 skips)",
    )
    bench.add_argument(
        "--json",
        type=Path,
        metavar="OUT",
        help="also save the figures, with the platform and the settings, to this JSON file",
    )
    bench.add_argument(
        "--baseline",
        type=Path,
        metavar="FILE",
        help="a file saved by --json: print each figure beside its saved one, as a speed-up",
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
