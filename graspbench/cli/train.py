"""``graspbench train``: a grasp network on a dataset."""

from __future__ import annotations

import argparse
from pathlib import Path

from graspbench.cli.options import (
    positive,
)
from graspbench.learning.config import ARCHITECTURES, INITS, LOSSES, SAM_PLACEMENTS, TrainArgs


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


def register(commands) -> None:
    """Add this command's parser to the ``graspbench`` subcommands."""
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
        type=positive(1),
        default=defaults.labels_per_image,
        help="K labels per training image, chosen once (default: %(default)s)",
    )
    train.add_argument(
        "--epochs", type=positive(1), default=20, help="epochs (default: %(default)s)"
    )
    train.add_argument(
        "--seed",
        type=positive(0),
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
        type=positive(1),
        default=defaults.batch_size,
        help="images per step (default: %(default)s)",
    )
    train.add_argument(
        "--lr", type=float, default=defaults.lr, help="Adam learning rate (default: %(default)s)"
    )
    train.add_argument(
        "--images", type=positive(1), help="train on only the first N training images"
    )
    train.add_argument(
        "--val-images",
        type=positive(1),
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
    train.add_argument("--threads", type=positive(1), help="torch CPU threads")
    train.add_argument(
        "--physical-val",
        type=positive(0),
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
