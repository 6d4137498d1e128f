"""Settings, names and errors of the learning stage, importable without torch (the CLI)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from graspbench.errors import GraspbenchError

ARCHITECTURES = ("fcn", "ggcnn2")
SAM_PLACEMENTS = ("none", "down", "up", "all")
"""Where the FCN has spatial attention blocks (the paper's ablation)."""
LOSSES = ("mlgsl", "imgmse", "pixmse", "mlgsl_log")
INITS = ("pytorch", "kaiming")
"""Weight initialisations: PyTorch's layer defaults (what the shipped checkpoints used), or
He/Kaiming normal for the ReLU layers with zero biases (see ``models.build_model``)."""
LEGACY_INIT = INITS[0]
"""PyTorch's initialisation, the default until He's: every run cached before then used it,
so run folders name the initialisation only when it is another."""
DEFAULT_INIT = INITS[1]
"""He's initialisation, which keeps MLGSL runs off the uniform plateau (``experiment init``)."""


class CheckpointError(GraspbenchError, ValueError):
    """A checkpoint that cannot be read or does not fit (the message names the file)."""


class TrainingError(GraspbenchError, ValueError):
    """Training that cannot start or that diverged (non-finite loss)."""


def log_path(out: Path) -> Path:
    """Where the epoch log of checkpoint ``out`` is written."""
    return Path(out).with_suffix(".csv")


def state_path(out: Path) -> Path:
    """Where the training state of checkpoint ``out`` is written (``learning.train``)."""
    return Path(out).with_suffix(".state.pt")


STOP_REASONS = ("patience", "cap")
"""Why a training run stopped: its patience ran out (validation had stopped improving, the
design's sense of converged), or it reached its epoch cap first."""


def stopped_by(epochs: int, best_epoch: int, cap: int, patience: int | None) -> str | None:
    """Why a run that has trained ``epochs`` epochs, best at ``best_epoch``, stops there.

    Args:
        epochs: Epochs trained.
        best_epoch: The epoch of its best validation score so far.
        cap: Its epoch cap.
        patience: Epochs in a row without a better score that stop it (None: no rule).

    Returns:
        "patience" where the patience rule stops it (even at the cap), "cap" where only the
        cap does, None where it trains on.
    """
    if patience is not None and epochs - best_epoch >= patience:
        return STOP_REASONS[0]
    return STOP_REASONS[1] if epochs >= cap else None


DEFAULT_VAL_FRACTION = 0.1
"""Share of the images, the last ones by index, held out for validation."""


@dataclass(frozen=True)
class TrainArgs:
    """Settings of one training run.

    Attributes:
        data: Dataset folder.
        out: Checkpoint path; the epoch log goes beside it as ``<stem>.csv``.
        arch: Network: ``fcn`` (the paper's) or ``ggcnn2``.
        loss: Training loss.
        labels_per_image: K labels per training image, chosen once (None: all).
        epochs: Passes over the training images.
        seed: Seeds initialisation, shuffling, the K-label choice and augmentation.
        sam: FCN: SAM blocks on these layers (the paper's ablation).
        init: Weight initialisation: PyTorch's layer defaults or He normal for the ReLU
            layers.
        batch_size: Images per step.
        lr: Adam learning rate.
        images: Train on only the first this many training images.
        val_fraction: Share of the dataset (its last images) used for validation.
        val_images: Validate on at most this many validation images each epoch (None: all).
        augment: Apply the random rotation and zoom.
        threads: Torch CPU threads (None: torch's default).
        physical_val_images: After each epoch, also execute the best grasp of this many
            validation images in their rebuilt scenes (physical Top-1), and keep the
            checkpoint by that rate instead of Top-1 (0: off).
        angle_weight: Factor on the loss's angle term (the paper: 1).
        width_weight: Factor on the loss's width term (the paper: 1). The paper's width
            unit, 150 px, is the width range of its 300-px images; a gripper that opens to
            a fifth of that in the image leaves the width error almost unweighted.
        patience: Stop once this many epochs in a row brought no better validation score
            (``epochs`` is then the cap); unset: train every epoch.
        channels_last: Hold the network channels-last, about 1.5 to 2 times faster on a
            CPU (docs/performance.md); off: PyTorch's default layout, the reference path.
            The checkpoint records it, and planners load it the same way.
    """

    data: Path
    out: Path
    arch: str = "fcn"
    loss: str = "mlgsl"
    labels_per_image: int | None = 2
    epochs: int = 20
    seed: int = 0
    sam: str = "none"
    init: str = DEFAULT_INIT
    batch_size: int = 16
    lr: float = 1e-3
    images: int | None = None
    val_fraction: float = DEFAULT_VAL_FRACTION
    val_images: int | None = None
    augment: bool = True
    threads: int | None = None
    physical_val_images: int = 0
    angle_weight: float = 1.0
    width_weight: float = 1.0
    patience: int | None = None
    channels_last: bool = True

    def __post_init__(self) -> None:
        if self.arch not in ARCHITECTURES:
            raise TrainingError(
                f"unknown architecture '{self.arch}': valid are {', '.join(ARCHITECTURES)}"
            )
        if self.loss not in LOSSES:
            raise TrainingError(f"unknown loss '{self.loss}': valid are {', '.join(LOSSES)}")
        if self.sam not in SAM_PLACEMENTS:
            raise TrainingError(f"unknown SAM placement '{self.sam}'")
        if self.init not in INITS:
            raise TrainingError(f"unknown init '{self.init}': valid are {', '.join(INITS)}")
        if self.arch == "ggcnn2" and self.sam != "none":
            raise TrainingError("GG-CNN2 has no SAM blocks; use --arch fcn for the ablation")
        if self.epochs < 1 or self.batch_size < 1 or not self.lr > 0:
            raise TrainingError("epochs and batch size must be at least 1, lr positive")
        if self.patience is not None and self.patience < 1:
            raise TrainingError("patience must be at least 1 epoch")
        if self.physical_val_images < 0:
            raise TrainingError("physical_val_images must be at least 0")
        if not (self.angle_weight >= 0 and self.width_weight >= 0):
            raise TrainingError("loss weights must be non-negative numbers")
