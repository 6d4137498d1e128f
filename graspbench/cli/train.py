"""``graspbench train``: a grasp network on a dataset."""

from __future__ import annotations

import argparse
from pathlib import Path

from graspbench.cli.fields import Flag, add_fields, from_args
from graspbench.learning.config import ARCHITECTURES, INITS, LOSSES, SAM_PLACEMENTS, TrainArgs

TRAIN_FIELDS = (
    "arch",
    "loss",
    "data",
    "labels_per_image",
    "epochs",
    "seed",
    "out",
    "sam",
    "batch_size",
    "lr",
    "images",
    "val_images",
    "init",
    "augment",
    "threads",
    "physical_val_images",
    "angle_weight",
    "width_weight",
    "patience",
    "channels_last",
)
"""The ``TrainArgs`` fields that ``graspbench train`` exposes, in the order of its help."""
TRAIN_FLAGS = {
    "arch": Flag(choices=ARCHITECTURES),
    "loss": Flag(choices=LOSSES),
    "data": Flag(required=True),
    "out": Flag(required=True),
    "seed": Flag(minimum=0),
    "patience": Flag(minimum=1, metavar="EPOCHS"),
    "sam": Flag(choices=SAM_PLACEMENTS),
    "init": Flag(choices=INITS),
    "augment": Flag(help="No random rotation and zoom"),
    "channels_last": Flag(help="Train in PyTorch's default memory layout (the reference path)"),
    "physical_val_images": Flag(name="--physical-val", minimum=0, metavar="N"),
}


def _train(args: argparse.Namespace) -> int:
    from graspbench.learning.config import log_path
    from graspbench.learning.train import train

    result = train(from_args(TrainArgs, args, TRAIN_FIELDS), resume=args.resume)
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


def register(commands) -> None:
    """Add this command's parser to the ``graspbench`` subcommands."""
    train = commands.add_parser("train", help="train a grasp network on a dataset")
    defaults = TrainArgs(data=Path("."), out=Path("."))
    add_fields(train, TrainArgs, TRAIN_FIELDS, TRAIN_FLAGS, defaults)
    train.add_argument(
        "--resume",
        action="store_true",
        help="continue from <out stem>.state.pt, the state saved after each epoch: an "
        "interrupted run, or a finished one under a higher --epochs or --patience "
        "(the other settings must be the same); without a state, train afresh",
    )
    train.set_defaults(handler=_train)
