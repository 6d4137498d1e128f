"""Checkpoints of grasp networks and prediction from them.

A checkpoint is a ``torch.save`` dict of plain types and tensors, loadable with
``torch.load(..., weights_only=True)``:

- ``format``: :data:`CHECKPOINT_FORMAT`;
- ``state_dict``: the network's weights;
- ``meta``: arch, sam, loss, q_activation, labels_per_image, image_size, dataset
  (manifest hash and options), training settings and metrics, graspbench version.
"""

from __future__ import annotations

import hashlib
import json
import pickle
import zipfile
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from graspbench.learning.config import ARCHITECTURES, CheckpointError
from graspbench.learning.models import (
    DOWNSAMPLING,
    WIDTH_SCALE_PX,
    build_model,
    network_input,
    quality,
)
from graspbench.maps import GraspMaps
from graspbench.outputs import replaced_on_success

CHECKPOINT_FORMAT = 1
REQUIRED_META = ("arch", "sam", "loss", "q_activation")
MAX_REASON_CHARS = 160
LAYOUT_KEY = "channels_last"
"""Metadata key: the memory layout the network was trained in (True: channels-last)."""


def manifest_hash(manifest: dict) -> str:
    """A short, stable hash of a dataset manifest's options and shard list."""
    key = {"options": manifest.get("options"), "shards": manifest.get("shards")}
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]


def save_checkpoint(path: Path, model: nn.Module, meta: dict) -> None:
    """Write a checkpoint atomically (a partial file never replaces a good one)."""
    save_weights(path, model.state_dict(), meta)


def save_weights(path: Path, weights: dict[str, torch.Tensor], meta: dict) -> None:
    """Write a checkpoint of a network's ``state_dict`` atomically (see ``save_checkpoint``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu().clone() for k, v in weights.items()}
    with replaced_on_success(path) as partial:
        torch.save({"format": CHECKPOINT_FORMAT, "state_dict": state, "meta": meta}, partial)


def load_checkpoint(path: Path, channels_last: bool | None = None) -> tuple[nn.Module, dict]:
    """The network (in eval mode) and metadata of a checkpoint.

    Args:
        path: The ``.pt`` file.
        channels_last: Hold the network channels-last, the fast layout, or in PyTorch's
            default layout (see ``build_model``). None: the layout the checkpoint was
            trained in (``meta["channels_last"]``; the default layout for checkpoints that
            predate the key), so that runs made with a checkpoint reproduce bit for bit.

    Raises:
        CheckpointError: Missing, corrupt, of another format, or weights that do not fit
            the architecture it names.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint")
    if not zipfile.is_zipfile(path):
        raise CheckpointError(f"{path}: not a readable checkpoint (not a torch.save archive)")
    try:
        blob = torch.load(path, map_location="cpu", weights_only=True)
    except (
        RuntimeError,
        EOFError,
        OSError,
        ValueError,
        zipfile.BadZipFile,
        pickle.UnpicklingError,
    ) as exc:
        raise CheckpointError(f"{path}: not a readable checkpoint ({_reason(exc)})") from None
    if not isinstance(blob, dict) or blob.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: not a format-{CHECKPOINT_FORMAT} graspbench checkpoint")
    meta = blob.get("meta")
    if not isinstance(meta, dict) or any(key not in meta for key in REQUIRED_META):
        raise CheckpointError(f"{path}: metadata lacks {', '.join(REQUIRED_META)}")
    if meta["arch"] not in ARCHITECTURES:
        raise CheckpointError(f"{path}: unknown architecture '{meta['arch']}'")
    try:
        if channels_last is None:
            channels_last = bool(meta.get(LAYOUT_KEY, False))
        model = build_model(meta["arch"], meta["sam"], channels_last=channels_last)
        model.load_state_dict(blob["state_dict"])
    except (ValueError, RuntimeError, KeyError, TypeError) as exc:
        raise CheckpointError(
            f"{path}: weights do not fit a {meta['arch']} network ({_reason(exc)})"
        ) from None
    model.eval()
    return model, meta


def _reason(exc: Exception) -> str:
    """One short printable line from a loader's (often multi-line) message."""
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    # A weights-only refusal names what it refused on its "Unsupported global" line.
    line = next((x for x in lines if "Unsupported global" in x), lines[0] if lines else "")
    printable = "".join(c for c in line if c.isprintable())
    return (printable or type(exc).__name__)[:MAX_REASON_CHARS]


def padded_size(side: int) -> int:
    """The next multiple of DOWNSAMPLING (px)."""
    return -(-side // DOWNSAMPLING) * DOWNSAMPLING


def forward_maps(model: nn.Module, depth: torch.Tensor) -> dict[str, torch.Tensor]:
    """Raw maps for depth (B, 1, H, W) in metres, any H and W (edge-padded to fit)."""
    height, width = depth.shape[-2:]
    pad_h, pad_w = padded_size(height) - height, padded_size(width) - width
    x = network_input(model, depth)
    if pad_h or pad_w:
        x = F.pad(x, (0, pad_w, 0, pad_h), mode="replicate")
    maps = model(x)
    return {name: value[..., :height, :width] for name, value in maps.items()}


def predict(model: nn.Module, meta: dict, depth: np.ndarray) -> GraspMaps:
    """Smoothed grasp maps for one depth image (H, W) in metres.

    Raises:
        ValueError: If the network's output is not finite.
    """
    with torch.inference_mode():
        maps = forward_maps(model, torch.from_numpy(np.ascontiguousarray(depth))[None, None])
        q = quality(maps["q"], meta["q_activation"])[0, 0].numpy()
        return GraspMaps.from_network(
            q,
            maps["cos"][0, 0].numpy(),
            maps["sin"][0, 0].numpy(),
            maps["width"][0, 0].numpy() * WIDTH_SCALE_PX,
        )
