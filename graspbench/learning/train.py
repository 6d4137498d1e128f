"""``graspbench train``: fit a grasp network to a dataset's sparse labels.

Adam, the paper's rotation-and-zoom augmentation, a fixed K-label choice per image, seeded
shuffling and initialisation, validation Top-1/Top-5 after every epoch in ``<out>.csv``,
an optional patience rule (stop after ``patience`` epochs without a better score), and the
best checkpoint (by validation Top-1, or with ``physical_val_images`` by the share of
validation images whose best grasp succeeds when executed) kept at ``out``.
"""

from __future__ import annotations

import csv
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch
from torch import nn
from torch.utils.data import DataLoader
from tqdm import tqdm

from graspbench.dataset.storage import load_dataset
from graspbench.learning.checkpoint import LAYOUT_KEY, manifest_hash, save_checkpoint
from graspbench.learning.config import TrainArgs, TrainingError
from graspbench.learning.data import GraspDataset
from graspbench.learning.evaluate import physical_scores, top_k
from graspbench.learning.losses import Q_ACTIVATION, LossWeights, loss_function
from graspbench.learning.models import (
    build_model,
    count_parameters,
    network_input,
)
from graspbench.provenance import package_versions

LOG_COLUMNS = (
    "epoch",
    "train_loss",
    "val_top1",
    "val_top5",
    "val_width_mae_px",
    "val_angle_mae_deg",
    "val_physical_top1",
    "seconds",
    "best",
)


def log_path(out: Path) -> Path:
    """Where the epoch log of checkpoint ``out`` is written."""
    return Path(out).with_suffix(".csv")


@dataclass
class TrainResult:
    """What a training run leaves besides its files.

    Attributes:
        meta: The best checkpoint's metadata, plus ``total_seconds`` of the whole run.
        model: The network after the last epoch (the checkpoint holds the best one).
    """

    meta: dict
    model: nn.Module


def train(args: TrainArgs, progress: bool = True) -> TrainResult:
    """Train and keep the best checkpoint (see :class:`TrainResult`).

    Raises:
        TrainingError: On bad settings or a non-finite loss.
        DatasetError: On an unreadable dataset or empty split.
    """
    if args.threads:
        torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    data = load_dataset(args.data)
    train_set = GraspDataset(
        data,
        "train",
        labels_per_image=args.labels_per_image,
        augment=args.augment,
        seed=args.seed,
        val_fraction=args.val_fraction,
        images=args.images,
    )
    val_set = GraspDataset(data, "val", labels_per_image=None, val_fraction=args.val_fraction)
    if args.val_images is not None:
        val_set.indices = val_set.indices[: args.val_images]
    model = build_model(args.arch, args.sam, args.init, channels_last=args.channels_last)
    optimiser = torch.optim.Adam(model.parameters(), lr=args.lr)
    loss_fn = loss_function(args.loss)
    weights = LossWeights(angle=args.angle_weight, width=args.width_weight)
    shuffle = torch.Generator().manual_seed(args.seed)
    loader = DataLoader(train_set, batch_size=args.batch_size, shuffle=True, generator=shuffle)
    q_activation = Q_ACTIVATION[args.loss]
    settings = {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(args).items()}
    meta: dict[str, Any] = {
        "arch": args.arch,
        "sam": args.sam,
        "init": args.init,
        "loss": args.loss,
        "q_activation": q_activation,
        "labels_per_image": args.labels_per_image,
        LAYOUT_KEY: args.channels_last,
        "image_size": int(data.options["image_size"]),
        "parameters": count_parameters(model),
        "dataset": {
            "path": str(args.data),
            "manifest_hash": manifest_hash(data.manifest),
            "options": data.options,
            "train_images": len(train_set),
            "val_images": len(val_set),
        },
        "training": settings,
        "versions": {**package_versions(), "torch": str(torch.__version__)},
    }
    log = log_path(args.out)
    log.parent.mkdir(parents=True, exist_ok=True)
    best, best_epoch = -1.0, 0
    started = time.perf_counter()
    with open(log, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=LOG_COLUMNS, lineterminator="\n")
        writer.writeheader()
        for epoch in range(1, args.epochs + 1):
            train_set.set_epoch(epoch)
            model.train()
            total, batches = 0.0, 0
            bar = tqdm(
                loader, desc=f"epoch {epoch}/{args.epochs}", disable=None if progress else True
            )
            for batch in bar:
                maps = model(network_input(model, batch["depth"]))
                loss = loss_fn(maps, batch["labels"], batch["mask"], weights)
                if not torch.isfinite(loss):
                    raise TrainingError(
                        f"the {args.loss} loss became {loss.item()} in epoch {epoch}; "
                        "lower --lr or check the dataset"
                    )
                optimiser.zero_grad()
                loss.backward()
                optimiser.step()
                total += loss.item()
                batches += 1
                bar.set_postfix(loss=f"{total / batches:.4f}")
            bar.close()
            scores = top_k(model, q_activation, val_set)
            physical = float("nan")
            if args.physical_val_images:
                physical = physical_scores(
                    model, q_activation, val_set, samples=0, images=args.physical_val_images
                ).top1_success
            score = physical if args.physical_val_images else scores.top1
            improved = score > best
            elapsed = time.perf_counter() - started
            if improved:
                best, best_epoch = score, epoch
                meta["metrics"] = {
                    "epoch": epoch,
                    "train_loss": total / max(batches, 1),
                    "val_top1": scores.top1,
                    "val_top5": scores.top5,
                    "val_width_mae_px": scores.width_mae_px,
                    "val_angle_mae_deg": scores.angle_mae_deg,
                    "val_physical_top1": physical,
                    "val_images": scores.images,
                    "selected_by": "val_physical_top1" if args.physical_val_images else "val_top1",
                }
                meta["seconds"] = elapsed
                save_checkpoint(args.out, model, meta)
            writer.writerow(
                {
                    "epoch": epoch,
                    "train_loss": f"{total / max(batches, 1):.6f}",
                    "val_top1": f"{scores.top1:.4f}",
                    "val_top5": f"{scores.top5:.4f}",
                    "val_width_mae_px": f"{scores.width_mae_px:.3f}",
                    "val_angle_mae_deg": f"{scores.angle_mae_deg:.2f}",
                    "val_physical_top1": f"{physical:.4f}",
                    "seconds": f"{elapsed:.1f}",
                    "best": int(improved),
                }
            )
            handle.flush()
            meta["epochs_run"] = epoch
            if args.patience is not None and epoch - best_epoch >= args.patience:
                break
    meta["total_seconds"] = time.perf_counter() - started
    return TrainResult(meta=meta, model=model.eval())
