"""The paper's four training losses, as pure functions of predicted maps and labels.

Every loss takes

- ``maps``: the network's raw output, a dict of (B, 1, H, W) tensors ``q``, ``cos``,
  ``sin``, ``width`` (see :mod:`graspbench.learning.models`);
- ``labels``: (B, K, 4) rows u (px), v (px), phi (rad), w (px), image frame;
- ``mask``: (B, K) bool, the real labels among the K rows;

and returns a scalar: the per-image loss (a sum over that image's labels for the per-label
losses, as in the paper) averaged over the batch. Angles enter as (cos 2phi, sin 2phi),
widths divided by ``WIDTH_SCALE_PX``. ``weights`` scales the angle and width terms; the
paper's losses are the default, both weights 1.
"""

from __future__ import annotations

import functools
import operator
from collections.abc import Callable
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from graspbench.grasp import JAW_SIZE_FRACTION
from graspbench.learning.config import LOSSES
from graspbench.learning.models import WIDTH_SCALE_PX

Q_ACTIVATION = {"mlgsl": "sigmoid", "mlgsl_log": "sigmoid", "imgmse": "linear", "pixmse": "linear"}
"""The quality activation each loss trains (MLGSL needs Q in (0, 1); the MSEs regress Q)."""
LOG_MSE_EPS = 1e-3
"""Added inside MLGSL+Log's logarithms: log(MSE) is unbounded below as the error vanishes,
and its gradient 1/MSE explodes; 1e-3 is an angle error of about 1 degree."""
FILLED_LENGTH_FRACTION = 1.0 / 3.0
"""ImgMSE fills the centre third of each grasp rectangle along the closing axis (GG-CNN)."""
MIN_HALF_EXTENT_PX = 0.5
"""A filled rectangle covers at least the label's own pixel, however narrow the grasp."""


@dataclass(frozen=True)
class LossWeights:
    """Factors on a loss's regression terms (the paper: both 1).

    Attributes:
        angle: Factor on the (cos 2phi, sin 2phi) squared errors.
        width: Factor on the squared error of w / ``WIDTH_SCALE_PX``.
    """

    angle: float = 1.0
    width: float = 1.0


PAPER_WEIGHTS = LossWeights()


def label_targets(labels: torch.Tensor) -> dict[str, torch.Tensor]:
    """Per-label regression targets (B, K): cos 2phi, sin 2phi, w / WIDTH_SCALE_PX."""
    phi = labels[..., 2]
    return {
        "cos": torch.cos(2 * phi),
        "sin": torch.sin(2 * phi),
        "width": labels[..., 3] / WIDTH_SCALE_PX,
    }


def label_pixels(labels: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """Flat pixel index (B, K) of each label's centre (nearest pixel, clamped in the image)."""
    col = labels[..., 0].round().long().clamp(0, width - 1)
    row = labels[..., 1].round().long().clamp(0, height - 1)
    return row * width + col


def gather(map_: torch.Tensor, pixels: torch.Tensor) -> torch.Tensor:
    """Values (B, K) of a (B, 1, H, W) map at flat pixel indices (B, K)."""
    return map_.flatten(1).gather(1, pixels)


def _at_labels(maps: dict[str, torch.Tensor], labels: torch.Tensor) -> dict[str, torch.Tensor]:
    height, width = maps["q"].shape[-2:]
    pixels = label_pixels(labels, height, width)
    return {name: gather(value, pixels) for name, value in maps.items()}


def _masked_image_mean(per_label: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Sum over each image's real labels, mean over the images that have any."""
    per_image = (per_label * mask).sum(dim=1)
    has = mask.any(dim=1)
    if not bool(has.any()):
        return per_label.sum() * 0.0
    return per_image[has].mean()


def _regression_terms(
    predicted: dict[str, torch.Tensor], labels: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-label squared errors (B, K) of the angle (cos and sin together) and the width."""
    target = label_targets(labels)
    angle = (predicted["cos"] - target["cos"]) ** 2 + (predicted["sin"] - target["sin"]) ** 2
    width = (predicted["width"] - target["width"]) ** 2
    return angle, width


def log_selection_probability(raw_q: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """Log P(p_i | Q) (B, K) with Q = sigmoid(raw_q) and P(p | Q) = Q(p) / sum of Q.

    Computed in log space (log-sigmoid and log-sum-exp), so that neither a tiny Q at a label
    nor a large image underflows.
    """
    height, width = raw_q.shape[-2:]
    log_q = F.logsigmoid(raw_q).flatten(1)
    log_total = torch.logsumexp(log_q, dim=1, keepdim=True)
    return log_q.gather(1, label_pixels(labels, height, width)) - log_total


def _mlgsl_terms(
    maps: dict[str, torch.Tensor], labels: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per-label (B, K) -log P(p_i | Q) and the angle and width squared errors."""
    angle, width = _regression_terms(_at_labels(maps, labels), labels)
    return -log_selection_probability(maps["q"], labels), angle, width


def mlgsl_loss(
    maps: dict[str, torch.Tensor],
    labels: torch.Tensor,
    mask: torch.Tensor,
    weights: LossWeights = PAPER_WEIGHTS,
) -> torch.Tensor:
    """MLGSL: sum over labels of -log P(p_i | Q) + MSE(phi_i) + MSE(w_i).

    Unlabelled pixels enter only through the normaliser of P.
    """
    nll, angle, width = _mlgsl_terms(maps, labels)
    return _masked_image_mean(nll + weights.angle * angle + weights.width * width, mask)


def mlgsl_log_loss(
    maps: dict[str, torch.Tensor],
    labels: torch.Tensor,
    mask: torch.Tensor,
    weights: LossWeights = PAPER_WEIGHTS,
) -> torch.Tensor:
    """MLGSL+Log: sum over labels of -log P(p_i | Q) + log MSE(phi_i) + log MSE(w_i)."""
    nll, angle, width = _mlgsl_terms(maps, labels)
    per_label = (
        nll
        + weights.angle * torch.log(angle + LOG_MSE_EPS)
        + weights.width * torch.log(width + LOG_MSE_EPS)
    )
    return _masked_image_mean(per_label, mask)


def pixmse_loss(
    maps: dict[str, torch.Tensor],
    labels: torch.Tensor,
    mask: torch.Tensor,
    weights: LossWeights = PAPER_WEIGHTS,
) -> torch.Tensor:
    """PixMSE: sum over labels of MSE(q_i, 1) + MSE(phi_i) + MSE(w_i), labelled pixels only."""
    at = _at_labels(maps, labels)
    angle, width = _regression_terms(at, labels)
    per_label = (at["q"] - 1.0) ** 2 + weights.angle * angle + weights.width * width
    return _masked_image_mean(per_label, mask)


def dense_targets(
    labels: torch.Tensor, mask: torch.Tensor, height: int, width: int
) -> dict[str, torch.Tensor]:
    """GG-CNN's dense targets (B, 1, H, W) from sparse labels.

    Each label fills the centre third of its grasp rectangle (along the closing axis; the
    full jaw across it) with Q = 1 and its cos 2phi, sin 2phi and width; every other pixel
    is a failure (Q = 0, zero angle and width maps). Later labels overwrite earlier ones.
    """
    batch = labels.shape[0]
    device = labels.device
    rows = torch.arange(height, device=device, dtype=labels.dtype).view(1, height, 1)
    cols = torch.arange(width, device=device, dtype=labels.dtype).view(1, 1, width)
    target = label_targets(labels)
    out = {name: torch.zeros(batch, height, width, device=device) for name in ("q", *target)}
    for k in range(labels.shape[1]):
        u, v, phi, w = (labels[:, k, i].view(batch, 1, 1) for i in range(4))
        du, dv = cols - u, rows - v
        # Closing axis (cos phi, -sin phi) in (u, v): v grows downwards.
        along = du * torch.cos(phi) - dv * torch.sin(phi)
        across = du * torch.sin(phi) + dv * torch.cos(phi)
        half_along = (w * FILLED_LENGTH_FRACTION / 2).clamp(min=MIN_HALF_EXTENT_PX)
        half_across = (w * JAW_SIZE_FRACTION / 2).clamp(min=MIN_HALF_EXTENT_PX)
        inside = (along.abs() <= half_along) & (across.abs() <= half_across)
        inside &= mask[:, k].view(batch, 1, 1)
        out["q"] = torch.where(inside, torch.ones_like(out["q"]), out["q"])
        for name, values in target.items():
            out[name] = torch.where(inside, values[:, k].view(batch, 1, 1), out[name])
    return {name: value.unsqueeze(1) for name, value in out.items()}


def imgmse_loss(
    maps: dict[str, torch.Tensor],
    labels: torch.Tensor,
    mask: torch.Tensor,
    weights: LossWeights = PAPER_WEIGHTS,
) -> torch.Tensor:
    """ImgMSE (GG-CNN2): per-pixel MSE over the whole image of Q, cos, sin and width."""
    height, width = maps["q"].shape[-2:]
    target = dense_targets(labels, mask, height, width)
    factor = {"q": 1.0, "cos": weights.angle, "sin": weights.angle, "width": weights.width}
    terms = [factor[name] * F.mse_loss(maps[name], target[name]) for name in factor]
    # In order (rounding depends on it), without sum()'s int start that the types reject.
    return functools.reduce(operator.add, terms)


LOSS_FUNCTIONS: dict[str, Callable[..., torch.Tensor]] = {
    "mlgsl": mlgsl_loss,
    "imgmse": imgmse_loss,
    "pixmse": pixmse_loss,
    "mlgsl_log": mlgsl_log_loss,
}


def loss_function(name: str) -> Callable[..., torch.Tensor]:
    """The loss called ``name`` (one of :data:`LOSSES`)."""
    if name not in LOSS_FUNCTIONS:
        raise ValueError(f"unknown loss '{name}': valid are {', '.join(LOSSES)}")
    return LOSS_FUNCTIONS[name]
