"""The on-disk form of a grasp dataset and how it is read back (no torch here).

A dataset folder holds ``manifest.json`` (options, seed, versions, camera, shard list,
timings) and shards ``shard-NNNNN.npz``, each with, for its ``n`` images:

- ``index`` (n,) int64 and ``seed`` (n,) uint64: image index and the environment seed that
  rebuilds its scene (``env.reset(seed=seed, options=scene["reset_options"])``);
- ``depth`` (n, H, W): metres as float16, or millimetres as uint16 (``depth_format``);
- ``mask`` (n, H, W) uint8: object index + 1 per pixel, 0 for the table;
- ``labels`` (n, max_labels, 4) float32: successful grasps (u px, v px, phi rad, w px),
  NaN-padded, and ``num_labels`` (n,);
- per-image counts of :data:`STAT_FIELDS` (attempts, screened, ...);
- ``scene`` (n,) JSON strings: seed, reset options, objects with resting poses (world
  frame, m, xyzw quaternions), objects removed while settling.
"""

from __future__ import annotations

import json
import zipfile
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from graspbench.errors import GraspbenchError

FORMAT_VERSION = 1
"""Version of the shard and manifest layout."""
MANIFEST = "manifest.json"
DEPTH_FORMATS = ("float16", "uint16_mm")
MM_PER_M = 1000.0
STAT_FIELDS = (
    "attempts",
    "no_depth",
    "off_object",
    "swept_out",
    "screened",
    "passed",
    "confirmed",
    "uniform_attempts",
    "uniform_labels",
    "steps",
)
"""Per-image labelling counts stored in every shard (see ``LabelStats``)."""
SHARD_ARRAYS = ("index", "seed", "depth", "mask", "labels", "num_labels", "scene", *STAT_FIELDS)


class DatasetError(GraspbenchError, ValueError):
    """A dataset that cannot be written or read (bad options, folder, manifest or shard)."""


def shard_name(shard: int) -> str:
    """File name of shard number ``shard``."""
    return f"shard-{shard:05d}.npz"


def encode_depth(depth: np.ndarray, depth_format: str) -> np.ndarray:
    """A depth image (m, float32) in its stored form."""
    if depth_format == "float16":
        return depth.astype(np.float16)
    if depth_format == "uint16_mm":
        return np.clip(np.rint(depth * MM_PER_M), 0, np.iinfo(np.uint16).max).astype(np.uint16)
    raise DatasetError(f"unknown depth format '{depth_format}'")


def decode_depth(stored: np.ndarray) -> np.ndarray:
    """Stored depth back to metres (float32); the format is read from the dtype."""
    if stored.dtype == np.float16:
        return stored.astype(np.float32)
    if stored.dtype == np.uint16:
        return (stored.astype(np.float32) / MM_PER_M).astype(np.float32)
    raise DatasetError(f"stored depth has an unknown dtype {stored.dtype}")


def read_manifest(root: Path) -> dict:
    """The manifest of the dataset in ``root``.

    Raises:
        DatasetError: If it is missing, unreadable or of another format version.
    """
    path = Path(root) / MANIFEST
    if not path.is_file():
        if not Path(root).is_dir():
            raise DatasetError(f"{root}: no such dataset folder")
        raise DatasetError(f"{root} is not a dataset folder: {MANIFEST} is missing")
    try:
        manifest = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DatasetError(f"{path}: unreadable manifest ({exc})") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT_VERSION:
        raise DatasetError(f"{path}: not a format-{FORMAT_VERSION} graspbench dataset manifest")
    return manifest


def read_shard(path: Path) -> dict[str, np.ndarray]:
    """Every array of one shard.

    Raises:
        DatasetError: If the file is not a complete, readable shard.
    """
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {name: data[name] for name in SHARD_ARRAYS}
    except (OSError, ValueError, KeyError, zipfile.BadZipFile, EOFError) as exc:
        raise DatasetError(f"{path}: not a readable dataset shard ({exc})") from None
    n = len(arrays["index"])
    if any(len(array) != n for array in arrays.values()):
        raise DatasetError(f"{path}: arrays of different lengths")
    return arrays


@dataclass
class GraspData:
    """A whole dataset in memory.

    Attributes:
        manifest: The dataset's manifest.
        arrays: The shards' arrays concatenated in image order (see the module docstring).
    """

    manifest: dict
    arrays: dict[str, np.ndarray]

    def __len__(self) -> int:
        return len(self.arrays["index"])

    @property
    def options(self) -> dict:
        """The options the dataset was generated with."""
        return self.manifest["options"]

    def depth(self, i: int) -> np.ndarray:
        """Depth image ``i`` in metres, (H, W) float32."""
        return decode_depth(self.arrays["depth"][i])

    def labels(self, i: int) -> np.ndarray:
        """The labels of image ``i``, (k, 4): u (px), v (px), phi (rad), w (px)."""
        return self.arrays["labels"][i, : int(self.arrays["num_labels"][i])]

    def scene(self, i: int) -> dict:
        """The scene record of image ``i``."""
        return json.loads(str(self.arrays["scene"][i]))


def load_dataset(root: Path, require_complete: bool = True) -> GraspData:
    """Read a dataset folder into memory.

    Args:
        root: The dataset folder.
        require_complete: Refuse a dataset whose generation did not finish.

    Raises:
        DatasetError: A missing or corrupt manifest or shard, or an unfinished dataset.
    """
    root = Path(root)
    manifest = read_manifest(root)
    if require_complete and not manifest.get("complete"):
        raise DatasetError(f"{root}: generation did not finish; resume it with --resume")
    entries = sorted(manifest.get("shards", []), key=lambda entry: entry["first"])
    if not entries:
        raise DatasetError(f"{root}: the dataset has no shards")
    parts = [read_shard(root / entry["file"]) for entry in entries]
    arrays = {name: np.concatenate([part[name] for part in parts]) for name in SHARD_ARRAYS}
    return GraspData(manifest=manifest, arrays=arrays)


def info_lines(data: GraspData) -> list[str]:
    """``graspbench dataset info``: what a dataset holds and what it cost."""
    a, options, manifest = data.arrays, data.options, data.manifest
    n = len(data)
    labels = a["num_labels"].astype(int)
    attempts = int(a["attempts"].sum())
    screened = int(a["screened"].sum())
    lines = [
        f"dataset: {options['scenes']} scenes, {n} images, {options['image_size']} px, "
        f"objects '{options['objects']}', seed {options['seed']}, labeller version "
        f"{manifest.get('labeller', 1)}"
        + (" (incomplete)" if not manifest.get("complete") else ""),
        f"labels: {int(labels.sum())} ({labels.mean():.2f} per image, median "
        f"{np.median(labels):.0f}, max {labels.max()}); images without a label: "
        f"{int((labels == 0).sum())}",
    ]
    edges = [0, 1, 2, 4, 8, 16, 32, options["max_labels"] + 1]
    edges = sorted(set(e for e in edges if e <= options["max_labels"] + 1))
    hist = []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        count = int(((labels >= lo) & (labels < hi)).sum())
        name = f"{lo}" if hi == lo + 1 else f"{lo}-{hi - 1}"
        hist.append(f"{name}: {count}")
    lines.append("labels per image: " + ", ".join(hist))
    uniform = int(a["uniform_attempts"].sum())
    lines.append(
        f"candidates: {attempts} tried, {screened} executed, "
        f"success ratio {labels.sum() / max(attempts, 1):.3f} of tried, "
        f"{labels.sum() / max(screened, 1):.3f} of executed; uniform candidates "
        f"{int(a['uniform_labels'].sum())}/{uniform} successful"
    )
    lines.append(
        "rejected without execution: "
        f"{int(a['swept_out'].sum())} by the descent sweep, {int(a['off_object'].sum())} "
        f"centred off every object, {int(a['no_depth'].sum())} without depth"
    )
    if options.get("confirm"):
        lines.append(
            f"confirmed by the full execution: {labels.sum()} of {int(a['confirmed'].sum())}"
        )
    objects: Counter = Counter()
    per_scene = []
    for i in range(n):
        scene = data.scene(i)
        per_scene.append(len(scene["objects"]))
        objects.update(obj["name"] for obj in scene["objects"])
    lines.append(
        f"objects used: {len(objects)} distinct, {np.mean(per_scene):.2f} per scene "
        f"(min {min(per_scene)}, max {max(per_scene)}); most common: "
        + ", ".join(f"{name} {count}" for name, count in objects.most_common(5))
    )
    seconds = float(manifest.get("seconds", 0.0))
    workers = manifest.get("workers", "?")
    if seconds > 0:
        lines.append(
            f"generation: {seconds:.0f} s with {workers} worker{'' if workers == 1 else 's'}: "
            f"{n / seconds:.2f} images/s, {attempts / seconds:.0f} candidates/s, "
            f"{screened / seconds:.0f} executed attempts/s, {labels.sum() / seconds:.0f} labels/s"
        )
        stage = manifest.get("stage_seconds", {})
        total = sum(stage.values()) or 1.0
        lines.append(
            "worker time: "
            + ", ".join(
                f"{k} {v:.0f} s ({100 * v / total:.0f} %)" for k, v in sorted(stage.items())
            )
        )
    return lines
