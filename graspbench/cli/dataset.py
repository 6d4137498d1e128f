"""``graspbench dataset``: generate a physically labelled dataset, or describe one."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from graspbench.cli.options import (
    add_executor_arguments,
    add_resume_overwrite,
    add_workers,
    executor_of,
    fraction,
    positive,
)
from graspbench.dataset.storage import DatasetError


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
            executor=executor_of(args),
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


def register(commands) -> None:
    """Add this command's parser to the ``graspbench`` subcommands."""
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
        "--images", type=positive(1), default=defaults.images, help="images (default: %(default)s)"
    )
    dataset.add_argument(
        "--objects",
        default=defaults.objects,
        metavar="SET|DIR",
        help="object set or folder (default: %(default)s, disjoint from the benchmark sets)",
    )
    dataset.add_argument(
        "--seed", type=positive(0), default=defaults.seed, help="base seed (default: 0)"
    )
    add_workers(dataset)
    add_executor_arguments(dataset)
    dataset.add_argument("--out", type=Path, help="dataset folder to write")
    dataset.add_argument(
        "--image-size",
        type=positive(8),
        default=defaults.image_size,
        help="square depth image side in pixels (default: %(default)s)",
    )
    dataset.add_argument(
        "--max-labels",
        type=positive(1),
        default=defaults.max_labels,
        help="stop labelling an image after this many successes (default: %(default)s)",
    )
    dataset.add_argument(
        "--attempts",
        type=positive(1),
        default=defaults.attempts,
        help="candidates tried per image at most (default: %(default)s)",
    )
    dataset.add_argument(
        "--uniform-fraction",
        type=fraction,
        default=defaults.uniform_fraction,
        help="share of candidates drawn uniformly over the image (default: %(default)s)",
    )
    dataset.add_argument(
        "--recipe-fraction",
        type=fraction,
        default=defaults.recipe_fraction,
        help="isolated scenes: share of images whose object is drawn family first from the "
        "set's recipe objects, the rest uniformly (default: %(default)s)",
    )
    dataset.add_argument(
        "--min-objects",
        type=positive(1),
        default=defaults.min_objects,
        help="clutter: fewest objects per scene (default: %(default)s)",
    )
    dataset.add_argument(
        "--max-objects",
        type=positive(1),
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
        type=positive(1),
        default=DEFAULT_SHARD_SIZE,
        help="images per shard file (default: %(default)s)",
    )
    dataset.add_argument("--no-noise", action="store_true", help="store noise-free depth images")
    dataset.add_argument(
        "--confirm",
        action="store_true",
        help="keep only labels that also succeed under the full benchmark execution (~3x slower)",
    )
    add_resume_overwrite(dataset, "dataset")
    dataset.set_defaults(handler=_dataset)
