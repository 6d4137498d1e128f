"""A PyTorch view of a graspbench dataset for training and validation.

Training sees ``labels_per_image = K`` labels of each image, chosen once per image from
(seed, image index) and never re-drawn: a model trained with K = 2 has seen exactly two
labels of every image, however many epochs it runs, which is what the paper's
data-efficiency experiment needs. Validation keeps all labels.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from graspbench.dataset.storage import DatasetError, GraspData, load_dataset
from graspbench.learning.augment import augment
from graspbench.learning.config import DEFAULT_VAL_FRACTION

SPLITS = ("train", "val", "all")
LABEL_CHOICE_STREAM = 11
"""Spawn key of the generator that picks an image's K training labels."""
AUGMENT_STREAM = 12
"""Spawn key of the generator that draws an image's augmentation in an epoch."""


def split_indices(
    n: int, split: str, val_fraction: float = DEFAULT_VAL_FRACTION, images: int | None = None
) -> np.ndarray:
    """Image indices of a split: validation is the last ``val_fraction`` of the images.

    Args:
        n: Images in the dataset.
        split: ``train``, ``val`` or ``all``.
        val_fraction: Share held out for validation (at least one image when n > 1).
        images: Keep only the first this many of the split (a smaller training set).
    """
    if split not in SPLITS:
        raise DatasetError(f"unknown split '{split}': valid are {', '.join(SPLITS)}")
    if not 0.0 <= val_fraction < 1.0:
        raise DatasetError("val_fraction must be in [0, 1)")
    n_val = 0 if n < 2 or val_fraction == 0 else max(1, round(n * val_fraction))
    ranges = {"train": np.arange(n - n_val), "val": np.arange(n - n_val, n), "all": np.arange(n)}
    chosen = ranges[split]
    if images is not None:
        if images > len(chosen):
            raise DatasetError(f"asked for {images} {split} images; the split has {len(chosen)}")
        chosen = chosen[:images]
    return chosen


def choose_labels(num_labels: int, k: int | None, seed: int, index: int) -> np.ndarray:
    """Positions of the labels image ``index`` keeps: K of them, fixed by (seed, index)."""
    if k is None or num_labels <= k:
        return np.arange(num_labels)
    rng = np.random.default_rng(np.random.SeedSequence([seed, index, LABEL_CHOICE_STREAM]))
    return np.sort(rng.choice(num_labels, size=k, replace=False))


class GraspDataset(Dataset):
    """Depth images with their (K chosen) grasp labels.

    Each item is a dict of tensors:

    - ``depth``: (1, H, W) float32, metres (camera frame, along the optical axis);
    - ``labels``: (L, 4) float32 rows u (px), v (px), phi (rad), w (px), padded with zeros;
    - ``mask``: (L,) bool, which rows are real labels (inside the image after augmentation);
    - ``index``: the image's dataset index.

    L is K for training with ``labels_per_image=K``, else the dataset's ``max_labels``.
    """

    def __init__(
        self,
        root: Path | GraspData,
        split: str = "train",
        labels_per_image: int | None = None,
        augment: bool = False,
        seed: int = 0,
        val_fraction: float = DEFAULT_VAL_FRACTION,
        images: int | None = None,
        min_labels: int = 1,
    ) -> None:
        """Open a dataset.

        Args:
            root: Dataset folder, or a dataset already in memory.
            split: ``train``, ``val`` or ``all``.
            labels_per_image: K labels kept per image (None: all of them).
            augment: Apply a random rotation and zoom per item (see :meth:`set_epoch`).
            seed: Fixes the K-label choice and the augmentation stream.
            val_fraction: Share of images (the last ones) in the validation split.
            images: Use only the first this many images of the split.
            min_labels: Skip images with fewer stored labels than this.
        """
        data = root if isinstance(root, GraspData) else load_dataset(Path(root))
        if labels_per_image is not None and labels_per_image < 1:
            raise DatasetError("labels_per_image must be at least 1")
        self.data = data
        self.labels_per_image = labels_per_image
        self.augment = augment
        self.seed = seed
        self.epoch = 0
        chosen = split_indices(len(data), split, val_fraction, images)
        counts = data.arrays["num_labels"][chosen]
        self.indices = chosen[counts >= min_labels]
        if len(self.indices) == 0:
            raise DatasetError(f"the {split} split has no image with {min_labels}+ labels")
        self.slots = labels_per_image or int(data.options["max_labels"])

    def __len__(self) -> int:
        return len(self.indices)

    def set_epoch(self, epoch: int) -> None:
        """Select the augmentation stream of an epoch (each epoch sees new transforms)."""
        self.epoch = epoch

    def chosen_labels(self, index: int) -> np.ndarray:
        """The labels image ``index`` (a dataset index) is trained with, (k, 4)."""
        labels = self.data.labels(index)
        return labels[choose_labels(len(labels), self.labels_per_image, self.seed, index)]

    def __getitem__(self, item: int) -> dict[str, torch.Tensor]:
        index = int(self.indices[item])
        depth = self.data.depth(index)
        labels = self.chosen_labels(index)
        inside = np.ones(len(labels), dtype=bool)
        if self.augment:
            rng = np.random.default_rng(
                np.random.SeedSequence([self.seed, self.epoch, index, AUGMENT_STREAM])
            )
            depth, labels, inside, _ = augment(depth, labels, rng)
        padded = np.zeros((self.slots, 4), dtype=np.float32)
        mask = np.zeros(self.slots, dtype=bool)
        padded[: len(labels)] = labels
        mask[: len(labels)] = inside
        return {
            "depth": torch.from_numpy(np.ascontiguousarray(depth, dtype=np.float32))[None],
            "labels": torch.from_numpy(padded),
            "mask": torch.from_numpy(mask),
            "index": torch.tensor(index),
        }
