"""``graspbench train``: fit a grasp network to a dataset's sparse labels.

Adam, the paper's rotation-and-zoom augmentation, a fixed K-label choice per image, seeded
shuffling and initialisation, validation Top-1/Top-5 after every epoch in ``<out>.csv``,
an optional patience rule (stop after ``patience`` epochs without a better score), and the
best checkpoint (by validation Top-1, or with ``physical_val_images`` by the share of
validation images whose best grasp succeeds when executed) kept at ``out``.

After every epoch the whole training state (weights, Adam's moments, the shuffling
generator, the epoch log, the best score so far) is written to ``<out>.state.pt``, so that
``resume`` continues an interrupted run where its last finished epoch left it, with the
same weights, log and checkpoint as a run that was never interrupted, and a finished run
can be continued under a higher epoch cap or a longer patience.
"""

from __future__ import annotations

import csv
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from pickle import UnpicklingError
from typing import Any
from zipfile import BadZipFile

import torch
from torch import nn
from torch.utils.data import DataLoader
from tqdm import tqdm

from graspbench.dataset.storage import load_dataset
from graspbench.learning.checkpoint import (
    LAYOUT_KEY,
    manifest_hash,
    save_checkpoint,
    save_weights,
)
from graspbench.learning.config import (
    TrainArgs,
    TrainingError,
    log_path,
    state_path,
    stopped_by,
)
from graspbench.learning.data import GraspDataset
from graspbench.learning.evaluate import physical_scores, top_k
from graspbench.learning.losses import Q_ACTIVATION, LossWeights, loss_function
from graspbench.learning.models import (
    build_model,
    count_parameters,
    network_input,
)
from graspbench.outputs import replaced_on_success
from graspbench.provenance import package_versions

STATE_FORMAT = 1
EXTENSIBLE_SETTINGS = ("epochs", "patience", "threads", "out", "data")
"""Settings a resumed run may change: the epoch cap (not below the epochs trained), the
stopping rule, the CPU threads (a resumed run equals an uninterrupted one bit for bit only
with the same threads), the checkpoint's path and the dataset's (a copy elsewhere, as on a
Ray worker: its manifest hash must still be the state's). Every other setting must be the
one the state was trained with."""


class ResumeError(TrainingError):
    """A saved training state that cannot continue this run (unreadable, other settings)."""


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


@dataclass
class TrainResult:
    """What a training run leaves besides its files.

    Attributes:
        meta: The best checkpoint's metadata, plus ``total_seconds`` of the whole run.
        model: The network after the last epoch (the checkpoint holds the best one).
    """

    meta: dict
    model: nn.Module


def train(args: TrainArgs, progress: bool = True, resume: bool = False) -> TrainResult:
    """Train and keep the best checkpoint (see :class:`TrainResult`).

    Args:
        args: The run's settings.
        progress: Show a progress bar per epoch.
        resume: Continue from ``state_path(args.out)`` if it exists (a run with the same
            settings, outside ``EXTENSIBLE_SETTINGS``); without a state, start afresh.
            A run already finished under ``args``' cap and patience trains nothing.

    Raises:
        TrainingError: On bad settings or a non-finite loss.
        ResumeError: If the state to resume cannot be read or was trained with other
            settings or data.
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
    settings = _settings(args)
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
    rows: list[dict[str, str]] = []
    best, best_epoch, done, before = -1.0, 0, 0, 0.0
    best_weights: dict[str, torch.Tensor] = {}
    best_meta: dict[str, Any] = {}
    resumable = resume and state_path(args.out).is_file()
    state = check_resumable(args, meta["dataset"]["manifest_hash"]) if resumable else None
    if state is None:
        # A fresh run must not leave an older run's state beside its own checkpoint.
        state_path(args.out).unlink(missing_ok=True)
    else:
        try:
            model.load_state_dict(state["model"])
            optimiser.load_state_dict(state["optimiser"])
            shuffle.set_state(state["shuffle"])
            torch.set_rng_state(state["torch_rng"])
        except (KeyError, RuntimeError, ValueError, TypeError) as exc:
            raise ResumeError(
                f"{state_path(args.out)}: its weights or optimiser do not fit this run "
                f"({type(exc).__name__}); delete it to train afresh"
            ) from None
        rows, best, best_epoch = state["log"], state["best"], state["best_epoch"]
        done, before = state["epoch"], state["seconds"]
        best_weights, best_meta = state.get("best_model", {}), state.get("best_meta", {})
        _restore_best(args, best_epoch, best_weights, best_meta)
        meta = {**state["meta"], "training": settings}
        # "versions" stays the first sitting's; each resumed sitting records its own.
        sitting = {
            "after_epoch": done,
            "versions": {**package_versions(), "torch": str(torch.__version__)},
        }
        meta["resumed"] = [*meta.get("resumed", []), sitting]
    log = log_path(args.out)
    log.parent.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter() - before
    with open(log, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=LOG_COLUMNS, lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
        handle.flush()
        epoch = done
        while not _finished(args, epoch, best_epoch):
            epoch += 1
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
            # Before the save: a checkpoint written now says how many epochs it had seen.
            meta["epochs_run"] = epoch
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
                best_weights = {k: v.detach().clone() for k, v in model.state_dict().items()}
                best_meta = dict(meta)
                save_checkpoint(args.out, model, meta)
            row = {
                "epoch": str(epoch),
                "train_loss": f"{total / max(batches, 1):.6f}",
                "val_top1": f"{scores.top1:.4f}",
                "val_top5": f"{scores.top5:.4f}",
                "val_width_mae_px": f"{scores.width_mae_px:.3f}",
                "val_angle_mae_deg": f"{scores.angle_mae_deg:.2f}",
                "val_physical_top1": f"{physical:.4f}",
                "seconds": f"{elapsed:.1f}",
                "best": str(int(improved)),
            }
            rows.append(row)
            writer.writerow(row)
            handle.flush()
            _write_state(
                args,
                {
                    "format": STATE_FORMAT,
                    "settings": settings,
                    "epoch": epoch,
                    "best": best,
                    "best_epoch": best_epoch,
                    "seconds": elapsed,
                    "log": rows,
                    "meta": meta,
                    "best_model": best_weights,
                    "best_meta": best_meta,
                    "model": model.state_dict(),
                    "optimiser": optimiser.state_dict(),
                    "shuffle": shuffle.get_state(),
                    "torch_rng": torch.get_rng_state(),
                },
            )
    meta["total_seconds"] = time.perf_counter() - started
    return TrainResult(meta=meta, model=model.eval())


def _settings(args: TrainArgs) -> dict[str, Any]:
    """The run's settings as plain values (paths as strings), as metadata records them."""
    return {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(args).items()}


def changed_settings(saved: dict[str, Any], args: TrainArgs) -> list[str]:
    """What a run recorded with settings ``saved`` may not go on under ``args``.

    Returns:
        Each setting outside ``EXTENSIBLE_SETTINGS`` that differs, as ``"key old -> new"``
        (empty: ``args`` trains the same run).
    """
    wanted = _settings(args)
    return [
        f"{key} {saved.get(key)!r} -> {wanted[key]!r}"
        for key in wanted
        if key not in EXTENSIBLE_SETTINGS and saved.get(key) != wanted[key]
    ]


def _finished(args: TrainArgs, epoch: int, best_epoch: int) -> bool:
    """Whether a run at ``epoch`` (best at ``best_epoch``) has reached its cap or patience."""
    return stopped_by(epoch, best_epoch, args.epochs, args.patience) is not None


def _write_state(args: TrainArgs, state: dict[str, Any]) -> None:
    """Save the training state atomically: an interrupted write keeps the previous one."""
    with replaced_on_success(state_path(args.out)) as partial:
        torch.save(state, partial)


def check_resumable(args: TrainArgs, data_hash: str) -> dict[str, Any]:
    """The state beside ``args.out``, checked that ``train(args, resume=True)`` can continue it.

    Args:
        args: The run's settings.
        data_hash: The manifest hash of the dataset it will train on
            (``learning.checkpoint.manifest_hash``).

    Raises:
        ResumeError: If the state cannot be read, or was trained with other settings or
            other data.
    """
    state = _read_state(args)
    if state["meta"]["dataset"]["manifest_hash"] != data_hash:
        raise ResumeError(
            f"{state_path(args.out)} was trained on another version of {args.data} "
            "(its manifest changed); train without --resume or choose another --out"
        )
    return state


def _read_state(args: TrainArgs) -> dict[str, Any]:
    """The saved state of ``args.out``'s run, checked against ``args``.

    Raises:
        ResumeError: If it cannot be read or was trained with other settings.
    """
    path = state_path(args.out)
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except (RuntimeError, EOFError, OSError, ValueError, BadZipFile, UnpicklingError) as exc:
        raise ResumeError(
            f"{path}: not a readable training state ({type(exc).__name__}); delete it to "
            "train afresh"
        ) from None
    if not isinstance(state, dict) or state.get("format") != STATE_FORMAT:
        raise ResumeError(f"{path}: not a format-{STATE_FORMAT} training state")
    changed = changed_settings(state["settings"], args)
    if changed:
        raise ResumeError(
            f"{path} was trained with other settings ({'; '.join(changed)}); "
            "train without --resume or choose another --out"
        )
    if args.epochs < state["epoch"]:
        raise ResumeError(
            f"{path} has trained {state['epoch']} epochs, more than --epochs {args.epochs}"
        )
    return state


def _restore_best(
    args: TrainArgs, best_epoch: int, weights: dict[str, torch.Tensor], meta: dict[str, Any]
) -> None:
    """Make ``args.out`` hold the state's best epoch again.

    An interruption between an epoch's checkpoint and its state leaves the checkpoint one
    epoch ahead of the state; the state's copy of the best weights puts it back.

    Raises:
        ResumeError: If the checkpoint is not the state's best and the state holds no copy.
    """
    if _checkpoint_epoch(args.out) == best_epoch:
        return
    if not weights:
        raise ResumeError(
            f"{state_path(args.out)}: the checkpoint {args.out} is not its best epoch "
            f"{best_epoch}, and the state holds no copy of it; delete it to train afresh"
        )
    save_weights(args.out, weights, meta)


def _checkpoint_epoch(path: Path) -> int | None:
    """The epoch a checkpoint was kept at (None: missing or unreadable)."""
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
        return int(blob["meta"]["metrics"]["epoch"])
    except (OSError, RuntimeError, EOFError, ValueError, KeyError, TypeError, BadZipFile,
            UnpicklingError):  # fmt: skip
        return None
