"""``graspbench dataset``: generate a physically labelled dataset, or describe one."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from graspbench.cli.fields import Flag, add_fields, from_args
from graspbench.cli.options import (
    add_executor_arguments,
    add_resume_overwrite,
    add_workers,
    executor_of,
    fraction,
)
from graspbench.dataset.storage import DatasetError

DATASET_FIELDS = (
    "scenes",
    "images",
    "objects",
    "seed",
    "image_size",
    "max_labels",
    "attempts",
    "uniform_fraction",
    "recipe_fraction",
    "solver_residual",
    "min_objects",
    "max_objects",
    "depth_format",
    "shard_size",
    "noise",
    "confirm",
)
"""The ``DatasetOptions`` fields that ``graspbench dataset`` exposes, in the order of its help."""


def _dataset_generate(args: argparse.Namespace) -> int:
    from graspbench.dataset.generate import DatasetOptions, generate_dataset
    from graspbench.dataset.storage import info_lines, load_dataset

    options = from_args(DatasetOptions, args, DATASET_FIELDS)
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
    from graspbench.dataset.generate import SCENE_TYPES, DatasetOptions
    from graspbench.dataset.storage import DEPTH_FORMATS

    dataset = commands.add_parser(
        "dataset",
        help="generate depth images with physically labelled grasps, or describe a dataset",
        description="Generate a dataset (graspbench dataset --scenes isolated --images N "
        "--out DIR) or describe one (graspbench dataset info DIR).",
    )
    dataset.add_argument("action", nargs="?", choices=("info",), help="describe DIR instead")
    dataset.add_argument("dir", nargs="?", type=Path, metavar="DIR", help="dataset folder (info)")
    flags = {
        "scenes": Flag(choices=tuple(SCENE_TYPES)),
        "objects": Flag(metavar="SET|DIR"),
        "seed": Flag(minimum=0),
        "image_size": Flag(minimum=8),
        "uniform_fraction": Flag(type=fraction),
        "recipe_fraction": Flag(type=fraction),
        "depth_format": Flag(choices=DEPTH_FORMATS),
        "noise": Flag(help="Store noise-free depth images"),
    }
    add_fields(dataset, DatasetOptions, DATASET_FIELDS, flags)
    add_workers(dataset)
    add_executor_arguments(dataset)
    dataset.add_argument("--out", type=Path, help="Dataset folder to write")
    add_resume_overwrite(dataset, "dataset")
    dataset.set_defaults(handler=_dataset)
