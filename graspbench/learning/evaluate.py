"""Offline evaluation of a grasp network on a dataset's validation images.

- Top-1 / Top-5 (the paper's metric): a predicted grasp is correct if some label of the
  image has IoU >= 25 % with it and an angle within 30 degrees; Top-1 scores the best
  grasp, Top-5 counts the image if any of its five best grasps is correct. All labels of
  each image are used.
- Physical accuracy and recall (beyond the paper, which used a learned discriminator): per
  image, grasps at pixels drawn uniformly over the image with the network's predicted
  angle, width and quality are executed in the rebuilt scene exactly as labels were
  (:class:`graspbench.dataset.labeller.Labeller`); a prediction is positive at q >= 0.5.
  The planner's best grasp on each image is executed the same way (physical Top-1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from graspbench.grasp import Grasp, angle_difference, grasps_match
from graspbench.learning.checkpoint import forward_maps
from graspbench.learning.data import GraspDataset
from graspbench.learning.models import WIDTH_SCALE_PX, quality
from graspbench.planners.selection import TOP_GRASPS, GraspMaps, select_grasps

EVAL_BATCH = 32
PHYSICAL_SAMPLES = 100
"""Uniformly drawn grasps executed per validation image (the paper's 100)."""
POSITIVE_QUALITY = 0.5
"""A predicted quality at or above this is a predicted success."""
PHYSICAL_STREAM = 21
"""Spawn key of the generator that draws the uniform pixels of an image."""


@dataclass(frozen=True)
class TopK:
    """Top-1 and Top-5 rates and the regression errors at the labels.

    Attributes:
        top1: Share of images whose best grasp matches a label.
        top5: Share of images with a match among the five best grasps.
        width_mae_px: Mean absolute width error (px) of the width map read at every label's
            pixel, against that label's width.
        angle_mae_deg: Mean absolute angle error (degrees, modulo 180) at the labels.
        images: Images scored.
    """

    top1: float
    top5: float
    width_mae_px: float
    angle_mae_deg: float
    images: int


@dataclass(frozen=True)
class Physical:
    """Physical agreement of predicted quality with executed outcomes.

    Attributes:
        accuracy: Share of sampled grasps whose prediction (q >= 0.5) matched the outcome.
        recall: Share of the successful sampled grasps that were predicted positive.
        precision: Share of the predicted positives that succeeded.
        top1_success: Share of images whose best grasp (the planner's first choice, peak
            selection) succeeded when executed.
        grasps: Sampled grasps executed.
        successes: How many of them succeeded.
        images: Validation images used.
    """

    accuracy: float
    recall: float
    precision: float
    top1_success: float
    grasps: int
    successes: int
    images: int


def predicted_maps(model: nn.Module, q_activation: str, depth: torch.Tensor) -> list[GraspMaps]:
    """Smoothed maps for a batch of depth images (B, 1, H, W), metres."""
    with torch.inference_mode():
        maps = forward_maps(model, depth)
        q = quality(maps["q"], q_activation).numpy()
        cos, sin = maps["cos"].numpy(), maps["sin"].numpy()
        width = maps["width"].numpy() * WIDTH_SCALE_PX
    return [
        GraspMaps.from_network(q[i, 0], cos[i, 0], sin[i, 0], width[i, 0]) for i in range(len(q))
    ]


def _label_grasps(labels: np.ndarray) -> list[Grasp]:
    return [Grasp(float(u), float(v), float(phi), float(w)) for u, v, phi, w in labels]


def top_k(model: nn.Module, q_activation: str, dataset: GraspDataset) -> TopK:
    """Top-1, Top-5 and label errors over a dataset (the validation split; all labels)."""
    hits1 = hits5 = 0
    width_errors: list[float] = []
    angle_errors: list[float] = []
    model.eval()
    for start in range(0, len(dataset), EVAL_BATCH):
        items = [dataset[i] for i in range(start, min(start + EVAL_BATCH, len(dataset)))]
        depth = torch.stack([item["depth"] for item in items])
        for item, maps in zip(items, predicted_maps(model, q_activation, depth), strict=True):
            labels = _label_grasps(dataset.data.labels(int(item["index"])))
            grasps = select_grasps(maps, TOP_GRASPS)
            correct = [any(grasps_match(g, label) for label in labels) for g in grasps]
            hits1 += bool(correct[0])
            hits5 += any(correct)
            for label in labels:
                at = maps.grasp_at(*_label_pixel(label, maps.width.shape))
                width_errors.append(abs(at.width - label.width))
                angle_errors.append(angle_difference(at.angle, label.angle))
    n = len(dataset)
    return TopK(
        top1=hits1 / n,
        top5=hits5 / n,
        width_mae_px=float(np.mean(width_errors)) if width_errors else float("nan"),
        angle_mae_deg=float(np.degrees(np.mean(angle_errors))) if angle_errors else float("nan"),
        images=n,
    )


def _label_pixel(label: Grasp, shape: tuple[int, int]) -> tuple[int, int]:
    """(row, col) of a label's centre, as the losses read it (nearest pixel, clamped)."""
    col, row = label.pixel
    return min(max(row, 0), shape[0] - 1), min(max(col, 0), shape[1] - 1)


def physical_scores(
    model: nn.Module,
    q_activation: str,
    dataset: GraspDataset,
    samples: int = PHYSICAL_SAMPLES,
    seed: int = 0,
    images: int | None = None,
    width_scale: float = 1.0,
) -> Physical:
    """Execute uniformly sampled predicted grasps in each rebuilt scene (see module doc).

    Args:
        model: The network.
        q_activation: Its quality activation.
        dataset: The validation images (their scenes are rebuilt from the stored seeds).
        samples: Grasps per image (0: only the best grasp is executed).
        seed: Seeds the uniform pixel draws (with each image's index).
        images: Use only the first this many images.
        width_scale: Factor on the predicted widths, as a planner's ``width_scale``.
    """
    from graspbench.dataset.generate import DatasetOptions, make_env, rebuild
    from graspbench.dataset.labeller import Labeller

    options = DatasetOptions.from_dict(dataset.data.options)
    env = make_env(options)
    predicted: list[bool] = []
    actual: list[bool] = []
    best_succeeded: list[bool] = []
    n_images = len(dataset) if images is None else min(images, len(dataset))
    try:
        for item_index in range(n_images):
            index = int(dataset.indices[item_index])
            obs, _ = rebuild(env, dataset.data.scene(index))
            depth = torch.from_numpy(obs["depth"])[None, None]
            maps = predicted_maps(model, q_activation, depth)[0].widened(width_scale)
            rng = np.random.default_rng(np.random.SeedSequence([seed, index, PHYSICAL_STREAM]))
            height, width = obs["depth"].shape
            rows = rng.integers(0, height, size=samples)
            cols = rng.integers(0, width, size=samples)
            labeller = Labeller.for_scene(env.scene, obs)
            best_succeeded.append(labeller.attempt(select_grasps(maps, 1)[0]))
            for row, col in zip(rows, cols, strict=True):
                grasp = maps.grasp_at(int(row), int(col))
                predicted.append(grasp.quality >= POSITIVE_QUALITY)
                actual.append(labeller.attempt(grasp))
            labeller.release()
    finally:
        env.close()
    p, a = np.array(predicted, dtype=bool), np.array(actual, dtype=bool)
    tp = int((p & a).sum())
    return Physical(
        accuracy=float((p == a).mean()) if len(a) else float("nan"),
        recall=tp / max(int(a.sum()), 1),
        precision=tp / max(int(p.sum()), 1),
        top1_success=float(np.mean(best_succeeded)) if best_succeeded else float("nan"),
        grasps=len(a),
        successes=int(a.sum()),
        images=n_images,
    )
