"""Grasp-map networks: the MLGSL paper's FCN (optionally with SAM blocks) and GG-CNN2.

Both map a depth image (B, 1, H, W) to four maps of the same size, in image frame:

- ``q``: grasp quality before its activation (see :data:`Q_ACTIVATIONS`);
- ``cos`` and ``sin``: cos 2phi and sin 2phi of the closing-axis angle (phi anticlockwise
  in the image, rad);
- ``width``: the opening width divided by :data:`WIDTH_SCALE_PX` (150 px).

H and W must be multiples of 4 (two 2x poolings, two 2x upsamplings).
"""

from __future__ import annotations

from typing import cast

import torch
from torch import nn

from graspbench.learning.config import ARCHITECTURES, DEFAULT_INIT, INITS, SAM_PLACEMENTS

Q_ACTIVATIONS = ("sigmoid", "linear")
"""How the raw ``q`` map becomes a quality: the MLGSL losses need Q in (0, 1) (sigmoid);
GG-CNN2's MSE losses regress it directly (linear, clipped to [0, 1] when planning)."""
WIDTH_SCALE_PX = 150.0
"""Width maps are in units of this many pixels (the paper's largest width)."""
DOWNSAMPLING = 4
"""Input sides must be multiples of this (two 2x poolings)."""
DEPTH_SCALE_M = 0.2
"""Depth relative to the table is divided by this before the network (heights <= 20 cm)."""
TABLE_PERCENTILE = 90
"""The table's depth is this percentile of the image (most pixels see the table)."""

FCN_CHANNELS = (16, 16, 32, 16)
"""Channels of the FCN's first two down layers, the next two, the dilated and up layers."""
FCN_DOWN_KERNELS = (11, 5, 5, 5)
FCN_DILATIONS = (2, 4)
DILATED_KERNEL = 5
UP_KERNEL = 3
SAM_KERNEL = 7
"""Kernel of the SAM block's convolution over the pooled channel maps (as in CBAM)."""

GGCNN2_CHANNELS = (16, 16, 32, 16)
"""GG-CNN2's published filter sizes."""


def preprocess(depth: torch.Tensor) -> torch.Tensor:
    """Network input from depth (B, 1, H, W) in metres: height above the table, scaled.

    The table is each image's :data:`TABLE_PERCENTILE` depth, so the input does not depend
    on the camera height; objects give positive values, about 1 per :data:`DEPTH_SCALE_M`.
    """
    table = table_depth(depth.flatten(1)).view(-1, 1, 1, 1)
    return ((table - depth) / DEPTH_SCALE_M).clamp(-1.0, 1.0)


def table_depth(flat: torch.Tensor) -> torch.Tensor:
    """The :data:`TABLE_PERCENTILE` of each row of ``flat`` (B, N), as ``torch.quantile``.

    The same linear interpolation between the two order statistics around the rank, with
    the rank computed in the input's dtype as ``torch.quantile`` computes it, so the value is
    bit-identical; two selections instead of a full sort of every image.
    """
    n = flat.shape[1]
    rank = torch.tensor(TABLE_PERCENTILE / 100.0, dtype=flat.dtype) * (n - 1)
    below_rank, above_rank = int(rank.floor()), int(rank.ceil())
    below = flat.kthvalue(below_rank + 1, dim=1).values
    if above_rank == below_rank:
        return below
    above = flat.kthvalue(above_rank + 1, dim=1).values
    return torch.lerp(below, above, rank - below_rank)


def input_memory_format(model: nn.Module) -> torch.memory_format:
    """The memory format a network's convolutions hold their weights in.

    Inputs are laid out the same way: a channels-last network fed a contiguous tensor
    converts it at its first convolution and converts back at each layer that lacks a
    channels-last kernel.
    """
    for weight in model.parameters():
        if weight.dim() == 4 and weight.shape[1] > 1:
            if not weight.is_contiguous() and weight.is_contiguous(
                memory_format=torch.channels_last
            ):
                return torch.channels_last
            return torch.contiguous_format
    return torch.contiguous_format


def network_input(model: nn.Module, depth: torch.Tensor) -> torch.Tensor:
    """The preprocessed depth (B, 1, H, W) in the network's memory format."""
    return preprocess(depth).contiguous(memory_format=input_memory_format(model))


class SpatialAttention(nn.Module):
    """A SAM block: max and mean over channels -> conv -> sigmoid gate on the features."""

    def __init__(self, kernel: int = SAM_KERNEL) -> None:
        super().__init__()
        self.conv = nn.Conv2d(2, 1, kernel, padding=kernel // 2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # noqa: D102
        pooled = torch.cat([x.amax(dim=1, keepdim=True), x.mean(dim=1, keepdim=True)], dim=1)
        return x * torch.sigmoid(self.conv(pooled))


class _Heads(nn.Module):
    """1x1 convolutions to the four output maps."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.q = nn.Conv2d(channels, 1, 1)
        self.cos = nn.Conv2d(channels, 1, 1)
        self.sin = nn.Conv2d(channels, 1, 1)
        self.width = nn.Conv2d(channels, 1, 1)

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        return {"q": self.q(x), "cos": self.cos(x), "sin": self.sin(x), "width": self.width(x)}


def _conv(c_in: int, c_out: int, kernel: int, dilation: int = 1) -> nn.Conv2d:
    return nn.Conv2d(c_in, c_out, kernel, padding=kernel // 2 * dilation, dilation=dilation)


class FCN(nn.Module):
    """The paper's fully convolutional grasp network.

    Four down layers (kernels 11, 5, 5, 5, ReLU; 2x max-pooling after the second and the
    fourth), two dilated 5x5 layers (dilation 2 and 4), two transposed-convolution up layers
    (kernel 3, stride 2) and 1x1 heads. ``sam`` adds a SAM block after each down layer, each
    up layer, both, or neither.
    """

    def __init__(self, sam: str = "none") -> None:
        super().__init__()
        if sam not in SAM_PLACEMENTS:
            raise ValueError(
                f"unknown SAM placement '{sam}': valid are {', '.join(SAM_PLACEMENTS)}"
            )
        self.sam = sam
        c1, c2, c3, c4 = FCN_CHANNELS
        k1, k2, k3, k4 = FCN_DOWN_KERNELS
        down_sam = sam in ("down", "all")
        up_sam = sam in ("up", "all")
        layers: list[nn.Module] = []
        for c_in, c_out, k, pool in (
            (1, c1, k1, False),
            (c1, c1, k2, True),
            (c1, c2, k3, False),
            (c2, c2, k4, True),
        ):
            layers += [_conv(c_in, c_out, k), nn.ReLU(inplace=True)]
            if down_sam:
                layers.append(SpatialAttention())
            if pool:
                layers.append(nn.MaxPool2d(2))
        d1, d2 = FCN_DILATIONS
        layers += [_conv(c2, c3, DILATED_KERNEL, d1), nn.ReLU(inplace=True)]
        layers += [_conv(c3, c3, DILATED_KERNEL, d2), nn.ReLU(inplace=True)]
        for c_in, c_out in ((c3, c4), (c4, c4)):
            layers += [
                nn.ConvTranspose2d(
                    c_in, c_out, UP_KERNEL, stride=2, padding=UP_KERNEL // 2, output_padding=1
                ),
                nn.ReLU(inplace=True),
            ]
            if up_sam:
                layers.append(SpatialAttention())
        self.features = nn.Sequential(*layers)
        self.heads = _Heads(c4)

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        """Raw maps (see the module docstring) from the preprocessed input (B, 1, H, W)."""
        return self.heads(self.features(x))


class GGCNN2(nn.Module):
    """GG-CNN2 as published (Morrison et al., 2019): about 66.7k parameters.

    Two 2x-pooled pairs of convolutions (kernels 11 and 5, then 5 and 5), two dilated 5x5
    layers (dilation 2 and 4), two bilinear 2x upsamplings each followed by a 3x3
    convolution, and 1x1 heads.
    """

    def __init__(self) -> None:
        super().__init__()
        c1, c2, c3, c4 = GGCNN2_CHANNELS
        d1, d2 = FCN_DILATIONS
        relu = nn.ReLU
        self.features = nn.Sequential(
            _conv(1, c1, 11), relu(inplace=True),
            _conv(c1, c1, 5), relu(inplace=True),
            nn.MaxPool2d(2),
            _conv(c1, c2, 5), relu(inplace=True),
            _conv(c2, c2, 5), relu(inplace=True),
            nn.MaxPool2d(2),
            _conv(c2, c3, DILATED_KERNEL, d1), relu(inplace=True),
            _conv(c3, c3, DILATED_KERNEL, d2), relu(inplace=True),
            nn.UpsamplingBilinear2d(scale_factor=2),
            _conv(c3, c4, 3), relu(inplace=True),
            nn.UpsamplingBilinear2d(scale_factor=2),
            _conv(c4, c4, 3), relu(inplace=True),
        )  # fmt: skip
        self.heads = _Heads(c4)

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        """Raw maps (see the module docstring) from the preprocessed input (B, 1, H, W)."""
        return self.heads(self.features(x))


def build_model(
    arch: str, sam: str = "none", init: str = DEFAULT_INIT, channels_last: bool = True
) -> nn.Module:
    """A freshly initialised network (drawn from torch's global generator).

    Args:
        arch: ``fcn`` or ``ggcnn2``.
        sam: SAM placement of the FCN (``none`` for GG-CNN2).
        init: ``pytorch`` keeps every layer's default; ``kaiming`` draws each convolution
            that feeds a ReLU from He's normal distribution with a zero bias (heads and SAM
            gates keep the default).
        channels_last: Hold the weights channels-last (NHWC), which oneDNN's CPU kernels
            run about twice as fast for these few-channel layers (docs/performance.md);
            False keeps PyTorch's default layout. The values are the same either way; a
            forward pass differs from the other layout's by float rounding only.
    """
    if init not in INITS:
        raise ValueError(f"unknown init '{init}': valid are {', '.join(INITS)}")
    if arch == "fcn":
        model: nn.Module = FCN(sam)
    elif arch == "ggcnn2":
        if sam != "none":
            raise ValueError("GG-CNN2 has no SAM blocks; use --arch fcn for the ablation")
        model = GGCNN2()
    else:
        raise ValueError(f"unknown architecture '{arch}': valid are {', '.join(ARCHITECTURES)}")
    if init == "kaiming":
        # PyTorch's default scales weights for a linear layer; after the dilated ReLU layers
        # it leaves 4-15 % of the spatial contrast that He's scale keeps (6 seeds measured).
        features = cast(nn.Sequential, model.features)
        for layer in features:
            if isinstance(layer, nn.Conv2d | nn.ConvTranspose2d):
                nn.init.kaiming_normal_(layer.weight, nonlinearity="relu")
                if layer.bias is not None:
                    nn.init.zeros_(layer.bias)
    if channels_last:
        for weight in model.parameters():
            if weight.dim() == 4:  # what Module.to(memory_format=...) converts
                weight.data = weight.data.contiguous(memory_format=torch.channels_last)
    return model


def quality(raw_q: torch.Tensor, activation: str) -> torch.Tensor:
    """The quality map in [0, 1] from the raw ``q`` map."""
    if activation == "sigmoid":
        return torch.sigmoid(raw_q)
    if activation == "linear":
        return raw_q.clamp(0.0, 1.0)
    raise ValueError(f"unknown Q activation '{activation}': valid are {', '.join(Q_ACTIVATIONS)}")


def count_parameters(model: nn.Module) -> int:
    """Trainable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)
