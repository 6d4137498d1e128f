"""The ``graspbench`` command line: parses arguments and dispatches, nothing more."""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

from graspbench import __version__
from graspbench.dataset.storage import DatasetError
from graspbench.determinism import reexec_pinned
from graspbench.errors import GraspbenchError
from graspbench.experiments.grid import DEFAULT_INIT, ExperimentError, ExperimentSettings
from graspbench.learning.config import (
    ARCHITECTURES,
    INITS,
    LOSSES,
    SAM_PLACEMENTS,
    TrainArgs,
)
from graspbench.protocols.ceiling import DEFAULT_CANDIDATES
from graspbench.sim.camera import DEFAULT_IMAGE_SIZE_PX

DEFAULT_RUNS = "runs"
"""Default parent of run folders (git-ignored; results/ holds only reference tables)."""
BENCH_PROTOCOL_WORKERS = (1, 2)
"""Worker counts the benchmark times each protocol with."""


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


def _run(args: argparse.Namespace) -> int:
    from graspbench.protocols.runner import run_protocol
    from graspbench.protocols.spec import load_protocol

    protocol = load_protocol(args.protocol).with_overrides(
        objects=args.objects, trials_per_object=args.trials, rounds=args.rounds, seed=args.seed
    )
    out = args.out or Path(DEFAULT_RUNS) / f"{_safe(protocol.name)}-{_safe(args.planner)}"
    try:
        run_protocol(
            protocol,
            args.planner,
            out,
            args.workers,
            args.resume,
            args.overwrite,
            planner_options=_planner_options(args),
            executor=_executor(args),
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


def _ceiling(args: argparse.Namespace) -> int:
    from graspbench.protocols.ceiling import measure_ceiling
    from graspbench.protocols.spec import load_protocol

    protocol = load_protocol(args.protocol).with_overrides(
        objects=args.objects, trials_per_object=args.trials, seed=args.seed
    )
    out = args.out or Path(DEFAULT_RUNS) / f"{_safe(protocol.name)}-ceiling"
    records = measure_ceiling(protocol, out, args.candidates, args.workers)
    solvable = sum(r.solvable for r in records)
    print((out / "per_object.csv").read_text(), end="")
    print(
        f"{solvable}/{len(records)} trials have a grasp that succeeds among "
        f"{args.candidates} candidates; tables written to {out}"
    )
    return 0


def _executor(args: argparse.Namespace):
    from graspbench.parallel import Executor

    return Executor(kind=args.executor, workers=args.workers, ray_address=args.ray_address)


def _add_executor_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--executor",
        choices=("local", "ray"),
        default="local",
        help="where the work runs: local processes (--workers) or a Ray cluster "
        "(default: %(default)s)",
    )
    parser.add_argument(
        "--ray-address",
        metavar="ADDR",
        help="with --executor ray: 'auto' or HOST:PORT of a running cluster; without it a "
        "local Ray instance with --workers CPUs is started",
    )


def _planner_option(text: str) -> tuple[str, object]:
    """``KEY=VALUE`` -> (key, value); the value is read as a TOML literal, else a string."""
    key, sep, raw = text.partition("=")
    if not sep or not key.isidentifier():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE with KEY a Python name, got '{text}'")
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover - Python 3.10
        import tomli as tomllib
    try:
        value = tomllib.loads(f"value = {raw}")["value"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key, value


def _add_planner_option_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--planner-option",
        type=_planner_option,
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="keyword argument of the planner's constructor, repeatable (VALUE read as a "
        'TOML literal: 3, 0.5, true, "text"; else as text), e.g. --planner-option top=5',
    )


def _planner_options(args: argparse.Namespace) -> dict:
    options: dict = dict(getattr(args, "planner_option", None) or [])
    if getattr(args, "model", None) is not None:
        options["model"] = str(args.model)
    if getattr(args, "selection", None) is not None:
        options["selection"] = args.selection
    if getattr(args, "width_scale", None) is not None:
        options["width_scale"] = args.width_scale
    return options


def _train(args: argparse.Namespace) -> int:
    from graspbench.learning.train import log_path, train

    result = train(
        TrainArgs(
            data=args.data,
            out=args.out,
            arch=args.arch,
            loss=args.loss,
            labels_per_image=args.labels_per_image,
            epochs=args.epochs,
            seed=args.seed,
            sam=args.sam,
            init=args.init,
            batch_size=args.batch_size,
            lr=args.lr,
            images=args.images,
            val_images=args.val_images,
            augment=not args.no_augment,
            threads=args.threads,
            angle_weight=args.angle_weight,
            width_weight=args.width_weight,
            physical_val_images=args.physical_val,
        )
    )
    meta = result.meta
    metrics = meta["metrics"]
    physical = metrics["val_physical_top1"]
    physical_text = (
        f"physical Top-1 {physical:.3f}"
        if physical == physical  # NaN when no validation grasp was executed
        else "physical Top-1 not measured (--physical-val 0)"
    )
    print(
        f"best epoch {metrics['epoch']}: val Top-1 {metrics['val_top1']:.3f}, "
        f"Top-5 {metrics['val_top5']:.3f} on {metrics['val_images']} images, "
        f"width error {metrics['val_width_mae_px']:.2f} px, {physical_text}; "
        f"{meta['total_seconds']:.0f} s in all"
    )
    print(f"checkpoint {args.out}, epoch log {log_path(args.out)}")
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    from graspbench.learning.checkpoint import load_checkpoint
    from graspbench.learning.data import GraspDataset
    from graspbench.learning.evaluate import physical_scores, top_k

    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    model, meta = load_checkpoint(args.model)
    val = GraspDataset(args.data, "val" if not args.all else "all", labels_per_image=None)
    if args.images is not None:
        val.indices = val.indices[: args.images]
    scores = top_k(model, meta["q_activation"], val)
    print(
        f"Top-1 {scores.top1:.3f}, Top-5 {scores.top5:.3f} over {scores.images} images; "
        f"at the labels: width error {scores.width_mae_px:.2f} px, "
        f"angle error {scores.angle_mae_deg:.1f} deg (mean absolute)"
    )
    if args.physical > 0:
        phys = physical_scores(
            model,
            meta["q_activation"],
            val,
            samples=args.samples,
            images=args.physical,
            width_scale=args.width_scale,
        )
        if phys.grasps:
            print(
                f"physical: accuracy {phys.accuracy:.3f}, recall {phys.recall:.3f}, precision "
                f"{phys.precision:.3f} over {phys.grasps} executed grasps on {phys.images} "
                f"images ({phys.successes} succeeded)"
            )
        best = round(phys.top1_success * phys.images)
        print(
            f"physical Top-1: the best grasp succeeded on {best}/{phys.images} images "
            f"({phys.top1_success:.3f})"
        )
    return 0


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
        planner_options=_planner_options(args),
    )
    for rank, grasp in enumerate(grasps[:5], start=1):
        print(
            f"{rank}: u {grasp.u:.1f} px, v {grasp.v:.1f} px, phi {grasp.angle:.3f} rad, "
            f"w {grasp.width:.1f} px, q {grasp.quality:.3f}"
        )
    print(f"picture written to {args.out}")
    return 0


def _add_learning(commands) -> None:
    defaults = TrainArgs(data=Path("."), out=Path("."))
    train = commands.add_parser("train", help="train a grasp network on a dataset")
    train.add_argument(
        "--arch",
        choices=ARCHITECTURES,
        default=defaults.arch,
        help="network (default: %(default)s, the paper's FCN)",
    )
    train.add_argument(
        "--loss", choices=LOSSES, default=defaults.loss, help="training loss (default: %(default)s)"
    )
    train.add_argument("--data", type=Path, required=True, help="dataset folder")
    train.add_argument(
        "--labels-per-image",
        type=_positive(1),
        default=defaults.labels_per_image,
        help="K labels per training image, chosen once (default: %(default)s)",
    )
    train.add_argument(
        "--epochs", type=_positive(1), default=20, help="epochs (default: %(default)s)"
    )
    train.add_argument(
        "--seed",
        type=_positive(0),
        default=defaults.seed,
        help="seed of initialisation, shuffling, label choice (default: 0)",
    )
    train.add_argument("--out", type=Path, required=True, help="checkpoint path (.pt)")
    train.add_argument(
        "--sam",
        choices=SAM_PLACEMENTS,
        default=defaults.sam,
        help="FCN: SAM blocks on these layers (default: %(default)s)",
    )
    train.add_argument(
        "--batch-size",
        type=_positive(1),
        default=defaults.batch_size,
        help="images per step (default: %(default)s)",
    )
    train.add_argument(
        "--lr", type=float, default=defaults.lr, help="Adam learning rate (default: %(default)s)"
    )
    train.add_argument(
        "--images", type=_positive(1), help="train on only the first N training images"
    )
    train.add_argument(
        "--val-images",
        type=_positive(1),
        help="validate on at most N images per epoch (default: all)",
    )
    train.add_argument(
        "--init",
        choices=INITS,
        default=defaults.init,
        help="weight initialisation: PyTorch's defaults or He normal for the ReLU layers "
        "(default: %(default)s)",
    )
    train.add_argument("--no-augment", action="store_true", help="no random rotation and zoom")
    train.add_argument("--threads", type=_positive(1), help="torch CPU threads")
    train.add_argument(
        "--physical-val",
        type=_positive(0),
        default=0,
        metavar="N",
        help="after each epoch execute the best grasp of N validation images and keep the "
        "checkpoint by that success rate instead of Top-1 (default: 0, off)",
    )
    for term in ("angle", "width"):
        train.add_argument(
            f"--{term}-weight",
            type=float,
            default=getattr(defaults, f"{term}_weight"),
            help=f"factor on the loss's {term} term (default: %(default)s, the paper's)",
        )
    train.set_defaults(handler=_train)

    evaluate = commands.add_parser(
        "evaluate", help="offline Top-1/Top-5 and physical accuracy/recall of a checkpoint"
    )
    evaluate.add_argument("--model", type=Path, required=True, help="checkpoint path")
    evaluate.add_argument("--data", type=Path, required=True, help="dataset folder")
    evaluate.add_argument(
        "--images", type=_positive(1), help="use only the first N validation images"
    )
    evaluate.add_argument(
        "--all", action="store_true", help="evaluate on every image, not only the validation split"
    )
    evaluate.add_argument(
        "--physical",
        type=_positive(0),
        default=100,
        help="images whose sampled grasps are executed (default: %(default)s; 0 skips)",
    )
    evaluate.add_argument(
        "--samples",
        type=_positive(0),
        default=100,
        help="uniformly sampled grasps executed per image; 0 executes only the best grasp "
        "(default: 100)",
    )
    evaluate.add_argument("--threads", type=_positive(1), help="torch CPU threads")
    evaluate.add_argument(
        "--width-scale",
        type=_positive_float,
        default=1.0,
        help="physical scores: open this many times the predicted width (default: 1)",
    )
    evaluate.set_defaults(handler=_evaluate)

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
    show.add_argument("--seed", type=_positive(0), default=0, help="scene seed (default: 0)")
    show.add_argument(
        "--scene",
        choices=("isolated", "pile", "packed"),
        default="isolated",
        help="scene type (default: %(default)s)",
    )
    show.add_argument(
        "--num-objects",
        type=_positive(1),
        default=1,
        help="objects in a pile or packed scene (default: 1)",
    )
    show.add_argument("--image-size", type=_positive(8), help="camera image side (px)")
    show.add_argument("--model", type=Path, help="checkpoint of a learned planner")
    show.add_argument(
        "--selection",
        choices=("peak", "sample"),
        help="learned planners: peak of Q (default) or sampling by Q",
    )
    show.add_argument(
        "--width-scale",
        type=_positive_float,
        help="learned planners: factor on the predicted width (default: the planner's)",
    )
    _add_planner_option_argument(show)
    show.add_argument("--out", type=Path, required=True, help="PNG file to write")
    show.set_defaults(handler=_show)


def _experiment(args: argparse.Namespace) -> int:
    from graspbench.experiments import paper, planners

    try:
        seeds = [int(seed) for seed in _names(args.seeds)]
    except ValueError:
        raise ExperimentError(
            f"--seeds takes whole numbers separated by commas, not '{args.seeds}'"
        ) from None
    if not seeds:
        raise ExperimentError("--seeds names no seed")
    trained_rows = args.name != "planners" or any(
        name not in planners.SHIPPED for name in _names(args.planners)
    )
    if args.data is None and trained_rows:
        raise ExperimentError(
            f"experiment {args.name} needs --data DIR (the dataset its runs train on)"
        )
    settings = ExperimentSettings(
        data=args.data or Path("."),
        runs=args.runs,
        epochs=args.epochs,
        seed=seeds[0],
        workers=args.workers,
        physical_images=args.physical_images,
        scale_images=args.scale_images,
        protocol=args.sim_protocol
        or ("clutter-paper" if args.name == "clutter" else "isolated-paper"),
        objects=args.sim_objects,
        overwrite=args.overwrite,
        init=args.init,
    )
    command = "graspbench " + " ".join(args.argv)
    if args.name == "planners":
        if args.init != DEFAULT_INIT:
            raise ExperimentError("--init applies to labels, sam and clutter, not planners")
        table = args.table or planners.PLANNERS_TABLE
        rows = planners.planner_table(
            _names(args.planners), _names(args.protocols), settings, table
        )
        paper.write_command(table, command)
    else:
        if args.name == "clutter":
            if args.clutter_data is None:
                raise ExperimentError("experiment clutter needs --clutter-data DIR")
            grid = paper.clutter_grid(args.clutter_data)
        elif args.name == "labels":
            grid = paper.labels_grid(subset_images=args.subset_images)
        elif args.name == "init":
            if args.init != DEFAULT_INIT:
                raise ExperimentError("experiment init trains every run under each --init")
            grid = paper.init_grid()
        else:
            grid = paper.sam_grid()
        tables = {
            "labels": paper.LABELS_TABLE,
            "sam": paper.SAM_TABLE,
            "clutter": paper.CLUTTER_TABLE,
            "init": paper.INIT_TABLE,
        }
        table = args.table or tables[args.name]
        inits = INITS if args.name == "init" else None
        rows = paper.run_table(grid, settings, table, command, seeds=seeds, inits=inits)
        if args.name == "labels":
            print(f"plot written to {paper.plot_labels(rows, table.with_suffix('.png'))}")
    print(f"{len(rows)} rows written to {table}")
    return 0


def _names(text: str) -> list[str]:
    return [name.strip() for name in text.split(",") if name.strip()]


def _add_experiment(commands) -> None:
    from graspbench.experiments.paper import SUBSET_IMAGES
    from graspbench.experiments.planners import DEFAULT_PLANNERS, PROTOCOL_CELLS

    defaults = ExperimentSettings(data=Path("."))
    experiment = commands.add_parser(
        "experiment",
        help="the paper's experiments: data efficiency, SAM ablation, planner table",
    )
    experiment.add_argument(
        "name",
        choices=("labels", "sam", "clutter", "init", "planners"),
        help="labels: losses x labels per image (results/data_efficiency.csv and .png); "
        "sam: SAM placements (results/sam.csv); clutter: single-object vs clutter training "
        "data on the clutter protocol (results/clutter_ablation.csv); init: the plateau-bound "
        "MLGSL runs and a control under each initialisation (results/init.csv); planners: "
        "every planner on every protocol (results/planners.csv)",
    )
    experiment.add_argument(
        "--data",
        type=Path,
        help="dataset the runs train and validate on (planners: only for the trained rows)",
    )
    experiment.add_argument(
        "--table", type=Path, help="table to write (default: the experiment's file in results/)"
    )
    experiment.add_argument(
        "--runs",
        type=Path,
        default=defaults.runs,
        help="folder of the cached training runs, shared by the experiments (default: %(default)s)",
    )
    experiment.add_argument(
        "--epochs",
        type=_positive(1),
        default=defaults.epochs,
        help="training epochs of every run (default: %(default)s)",
    )
    experiment.add_argument(
        "--seeds",
        default=str(defaults.seed),
        help="comma-separated seeds; labels, sam and clutter repeat every run with each "
        "(rows per seed), planners trains with the first (default: %(default)s)",
    )
    experiment.add_argument(
        "--workers",
        type=_positive(1),
        default=defaults.workers,
        help="runs trained at once, one process and thread each; protocol workers of the "
        "planner table (default: %(default)s)",
    )
    experiment.add_argument(
        "--physical-images",
        type=_positive(0),
        default=defaults.physical_images,
        help="validation images with 100 executed uniform grasps each, for accuracy and "
        "recall (default: %(default)s)",
    )
    experiment.add_argument(
        "--scale-images",
        type=_positive(1),
        default=defaults.scale_images,
        help="validation images that choose each run's width scale (default: %(default)s)",
    )
    experiment.add_argument(
        "--sim-protocol",
        metavar="NAME|FILE",
        help="protocol every run is evaluated on in simulation (default: isolated-paper; "
        "clutter-paper for experiment clutter)",
    )
    experiment.add_argument(
        "--sim-objects",
        metavar="SET|DIR",
        help="object set of that protocol (default: the protocol's own)",
    )
    experiment.add_argument(
        "--subset-images",
        type=_positive(1),
        default=SUBSET_IMAGES,
        help="labels: training images of the small-dataset runs (default: %(default)s)",
    )
    experiment.add_argument(
        "--clutter-data",
        type=Path,
        help="clutter: the collision-free clutter dataset (graspbench dataset --scenes clutter)",
    )
    experiment.add_argument(
        "--planners",
        default=",".join(DEFAULT_PLANNERS),
        help="planners: comma-separated rows (default: %(default)s)",
    )
    experiment.add_argument(
        "--protocols",
        default=",".join(PROTOCOL_CELLS),
        help="planners: comma-separated protocols, NAME or NAME:OBJECTS (default: %(default)s)",
    )
    experiment.add_argument(
        "--init",
        choices=INITS,
        default=defaults.init,
        help="labels, sam, clutter: weight initialisation of every run; other than the "
        "default, run folders and rows say it; init uses each (default: %(default)s)",
    )
    experiment.add_argument(
        "--overwrite",
        action="store_true",
        help="retrain runs and rerun protocol cells made with other settings",
    )
    experiment.set_defaults(handler=_experiment)


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)


def _report(args: argparse.Namespace) -> int:
    from graspbench.protocols.compare import markdown_report

    table = markdown_report(args.runs)
    print(table, end="")
    if args.out:
        args.out.write_text(table)
    return 0


def _compare(args: argparse.Namespace) -> int:
    from graspbench.protocols.compare import compare_runs

    regressed, lines = compare_runs(args.baseline, args.new, exact=args.exact)
    for line in lines:
        print(line)
    return 1 if regressed else 0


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


def _dataset_generate(args: argparse.Namespace) -> int:
    from graspbench.dataset.generate import DatasetOptions, generate_dataset
    from graspbench.dataset.storage import info_lines, load_dataset

    options = DatasetOptions(
        scenes=args.scenes,
        images=args.images,
        objects=args.objects,
        seed=args.seed,
        image_size=args.image_size,
        noise=not args.no_noise,
        max_labels=args.max_labels,
        attempts=args.attempts,
        uniform_fraction=args.uniform_fraction,
        min_objects=args.min_objects,
        max_objects=args.max_objects,
        depth_format=args.depth_format,
        shard_size=args.shard_size,
        confirm=args.confirm,
        recipe_fraction=args.recipe_fraction,
    )
    try:
        generate_dataset(
            options,
            args.out,
            args.workers,
            args.resume,
            args.overwrite,
            executor=_executor(args),
        )
    except KeyboardInterrupt:
        print(
            f"graspbench: interrupted; finished shards are in {args.out}; --resume continues",
            file=sys.stderr,
        )
        return 130
    for line in info_lines(load_dataset(args.out)):
        print(line)
    return 0


def _dataset_info(args: argparse.Namespace) -> int:
    from graspbench.dataset.storage import info_lines, load_dataset

    for line in info_lines(load_dataset(args.dir, require_complete=False)):
        print(line)
    return 0


def _fraction(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a number") from None
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"{value} is not in [0, 1]")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a number") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"{value} is not positive")
    return value


def _dataset(args: argparse.Namespace) -> int:
    if args.action == "info":
        if args.dir is None:
            raise DatasetError("dataset info needs the dataset folder: graspbench dataset info DIR")
        return _dataset_info(args)
    if args.dir is not None:
        raise DatasetError(f"unexpected argument '{args.dir}'; the folder is given with --out")
    if args.out is None:
        raise DatasetError("dataset generation needs --out DIR")
    return _dataset_generate(args)


def _add_dataset(commands) -> None:
    from graspbench.dataset.generate import DEFAULT_SHARD_SIZE, SCENE_TYPES, DatasetOptions
    from graspbench.dataset.storage import DEPTH_FORMATS

    defaults = DatasetOptions()
    dataset = commands.add_parser(
        "dataset",
        help="generate depth images with physically labelled grasps, or describe a dataset",
        description="Generate a dataset (graspbench dataset --scenes isolated --images N "
        "--out DIR) or describe one (graspbench dataset info DIR).",
    )
    dataset.add_argument("action", nargs="?", choices=("info",), help="describe DIR instead")
    dataset.add_argument("dir", nargs="?", type=Path, metavar="DIR", help="dataset folder (info)")
    dataset.add_argument(
        "--scenes",
        choices=tuple(SCENE_TYPES),
        default=defaults.scenes,
        help="one object per image, or a pile of objects (default: %(default)s)",
    )
    dataset.add_argument(
        "--images", type=_positive(1), default=defaults.images, help="images (default: %(default)s)"
    )
    dataset.add_argument(
        "--objects",
        default=defaults.objects,
        metavar="SET|DIR",
        help="object set or folder (default: %(default)s, disjoint from the benchmark sets)",
    )
    dataset.add_argument(
        "--seed", type=_positive(0), default=defaults.seed, help="base seed (default: 0)"
    )
    dataset.add_argument(
        "--workers",
        type=_positive(1),
        default=1,
        help="worker processes, or Ray actors (default: 1)",
    )
    _add_executor_arguments(dataset)
    dataset.add_argument("--out", type=Path, help="dataset folder to write")
    dataset.add_argument(
        "--image-size",
        type=_positive(8),
        default=defaults.image_size,
        help="square depth image side in pixels (default: %(default)s)",
    )
    dataset.add_argument(
        "--max-labels",
        type=_positive(1),
        default=defaults.max_labels,
        help="stop labelling an image after this many successes (default: %(default)s)",
    )
    dataset.add_argument(
        "--attempts",
        type=_positive(1),
        default=defaults.attempts,
        help="candidates tried per image at most (default: %(default)s)",
    )
    dataset.add_argument(
        "--uniform-fraction",
        type=_fraction,
        default=defaults.uniform_fraction,
        help="share of candidates drawn uniformly over the image (default: %(default)s)",
    )
    dataset.add_argument(
        "--recipe-fraction",
        type=_fraction,
        default=defaults.recipe_fraction,
        help="isolated scenes: share of images whose object is drawn family first from the "
        "set's recipe objects, the rest uniformly (default: %(default)s)",
    )
    dataset.add_argument(
        "--min-objects",
        type=_positive(1),
        default=defaults.min_objects,
        help="clutter: fewest objects per scene (default: %(default)s)",
    )
    dataset.add_argument(
        "--max-objects",
        type=_positive(1),
        default=defaults.max_objects,
        help="clutter: most objects per scene (default: %(default)s)",
    )
    dataset.add_argument(
        "--depth-format",
        choices=DEPTH_FORMATS,
        default=defaults.depth_format,
        help="stored depth: float16 metres or uint16 millimetres (default: %(default)s)",
    )
    dataset.add_argument(
        "--shard-size",
        type=_positive(1),
        default=DEFAULT_SHARD_SIZE,
        help="images per shard file (default: %(default)s)",
    )
    dataset.add_argument("--no-noise", action="store_true", help="store noise-free depth images")
    dataset.add_argument(
        "--confirm",
        action="store_true",
        help="keep only labels that also succeed under the full benchmark execution (~3x slower)",
    )
    again = dataset.add_mutually_exclusive_group()
    again.add_argument("--resume", action="store_true", help="continue an interrupted dataset")
    again.add_argument("--overwrite", action="store_true", help="replace a dataset in --out")
    dataset.set_defaults(handler=_dataset)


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
    bench.add_argument(
        "--label-images",
        type=_positive(0),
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
    bench.add_argument(
        "--workers",
        type=_positive(1),
        default=2,
        help="worker processes of the labelling benchmark (default: %(default)s)",
    )
    bench.add_argument(
        "--planners",
        default="random,mlgsl,ggcnn2",
        help="comma-separated planners whose CTPG is timed ('' skips; default: %(default)s)",
    )
    bench.add_argument(
        "--plan-calls",
        type=_positive(1),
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
        type=_positive(1),
        help="override the trials per object (isolated) or rounds (clutter) of the timed "
        "protocols (default: the protocols' own)",
    )
    bench.set_defaults(handler=_bench)

    _add_experiment(commands)

    from graspbench.planners import planner_names
    from graspbench.protocols.spec import protocol_names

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
    run.add_argument(
        "--protocol",
        required=True,
        help=f"protocol: {', '.join(protocol_names())}, or a path to a .toml file",
    )
    run.add_argument("--objects", metavar="SET|DIR", help="override the protocol's object set")
    run.add_argument(
        "--trials", type=_positive(1), help="isolated: override the attempts per object"
    )
    run.add_argument("--rounds", type=_positive(1), help="clutter-type: override the rounds")
    run.add_argument("--seed", type=_positive(0), help="override the protocol's base seed")
    run.add_argument(
        "--workers",
        type=_positive(1),
        default=1,
        help="worker processes, or Ray actors (default: 1)",
    )
    _add_executor_arguments(run)
    run.add_argument("--out", type=Path, help=f"output folder (default: {DEFAULT_RUNS}/...)")
    run.add_argument("--model", type=Path, help="checkpoint for a learned planner (mlgsl, ggcnn2)")
    run.add_argument(
        "--selection",
        choices=("peak", "sample"),
        help="learned planners: the peak of Q (default) or a pixel sampled in proportion to Q",
    )
    run.add_argument(
        "--width-scale",
        type=_positive_float,
        help="learned planners: open this many times the predicted width (default: the "
        "planner's, chosen on validation images: mlgsl 1.15, ggcnn2 2.0)",
    )
    _add_planner_option_argument(run)
    again = run.add_mutually_exclusive_group()
    again.add_argument("--resume", action="store_true", help="continue an interrupted run")
    again.add_argument("--overwrite", action="store_true", help="replace a run in --out")
    run.set_defaults(handler=_run)

    ceiling = commands.add_parser(
        "ceiling",
        help="how many trials of an isolated protocol some grasp can win (a bound on planners)",
    )
    ceiling.add_argument("--protocol", required=True, help="isolated protocol name or .toml path")
    ceiling.add_argument("--objects", metavar="SET|DIR", help="override the protocol's object set")
    ceiling.add_argument("--trials", type=_positive(1), help="override the trials per object")
    ceiling.add_argument("--seed", type=_positive(0), help="override the protocol's base seed")
    ceiling.add_argument(
        "--candidates",
        type=_positive(1),
        default=DEFAULT_CANDIDATES,
        help="candidate grasps executed per trial scene (default: %(default)s)",
    )
    ceiling.add_argument(
        "--workers", type=_positive(1), default=1, help="worker processes (default: 1)"
    )
    ceiling.add_argument(
        "--out", type=Path, help=f"output folder (default: {DEFAULT_RUNS}/<protocol>-ceiling)"
    )
    ceiling.set_defaults(handler=_ceiling)

    report = commands.add_parser("report", help="compare runs in a markdown table")
    report.add_argument("runs", nargs="+", type=Path, metavar="DIR", help="run folders")
    report.add_argument("--out", type=Path, help="also write the table to this file")
    report.set_defaults(handler=_report)

    compare = commands.add_parser(
        "compare", help="exit 1 if NEW's success or removal rate is significantly lower"
    )
    compare.add_argument("baseline", type=Path, metavar="BASELINE_DIR")
    compare.add_argument("new", type=Path, metavar="NEW_DIR")
    compare.add_argument(
        "--exact",
        action="store_true",
        help="also fail if trials.csv differs outside its timing columns (same-seed reruns)",
    )
    compare.set_defaults(handler=_compare)

    _add_dataset(commands)
    _add_learning(commands)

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


if __name__ == "__main__":
    sys.exit(main())
