"""Planners backed by a trained grasp network: ``mlgsl`` and ``ggcnn2``.

The network predicts dense maps from the depth image; grasps are the peaks of the
smoothed quality map (local-maximum suppression), best first, or with
``selection="sample"`` pixels drawn in proportion to Q (the paper's sampling model).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from graspbench.grasp import Grasp
from graspbench.planners import Observation
from graspbench.planners.selection import (
    DEFAULT_WIDTH_SCALE,
    SELECTIONS,
    TOP_GRASPS,
    select_grasps,
)
from graspbench.resources import data_root

MODELS_DIR = data_root() / "models"
"""The shipped checkpoints (``models/`` of the data root, see ``graspbench.resources``)."""
MODELS_ENV = "GRASPBENCH_MODELS"
"""Environment variable naming another folder of default checkpoints (remote workers)."""


def models_root() -> Path:
    """The folder of the default checkpoints (``$GRASPBENCH_MODELS`` or ``MODELS_DIR``)."""
    return Path(os.environ.get(MODELS_ENV, MODELS_DIR))


DEFAULT_CHECKPOINTS = {"mlgsl": "mlgsl.pt", "ggcnn2": "ggcnn2.pt"}


class LearnedPlanner:
    """A planner that runs a grasp-network checkpoint.

    Args:
        model: Checkpoint path (default: the shipped checkpoint of this planner's name).
        selection: ``peak`` (default) or ``sample``.
        top: Grasps returned, best first.
        threads: Torch CPU threads (None: torch's default). One by default: a reduction
            split over more threads sums in another order, and a last-digit difference in a
            width can change a grasp's physics, so results would depend on the core count
            and the executor.
        width_scale: Factor on the predicted width of the executed grasps (None: the
            planner's ``default_width_scale``).
        channels_last: Run the network channels-last (about twice as fast on a CPU) or
            in PyTorch's default layout; the maps differ by float rounding only, but a
            rounding difference in a width can change the physics of a grasp. None: the
            layout the checkpoint was trained in (see ``load_checkpoint``).
    """

    name = "learned"
    architecture: str | None = None
    """The network this planner's name stands for (None: whatever the checkpoint holds)."""
    default_checkpoint: str | None = None
    default_width_scale: float = DEFAULT_WIDTH_SCALE

    def __init__(
        self,
        model: str | Path | None = None,
        selection: str = "peak",
        top: int = TOP_GRASPS,
        threads: int | None = 1,
        width_scale: float | None = None,
        channels_last: bool | None = None,
    ) -> None:
        import torch

        from graspbench.learning.checkpoint import load_checkpoint

        if selection not in SELECTIONS:
            raise ValueError(f"unknown selection '{selection}': valid are {', '.join(SELECTIONS)}")
        if width_scale is None:
            width_scale = self.default_width_scale
        if not width_scale > 0:
            raise ValueError(f"width_scale must be positive, got {width_scale}")
        if model is None:
            if self.default_checkpoint is None:
                raise ValueError("a learned planner needs model=PATH (--model)")
            model = models_root() / self.default_checkpoint
        if threads:
            torch.set_num_threads(threads)
        self.path = Path(model)
        self.model, self.meta = load_checkpoint(self.path, channels_last=channels_last)
        if self.architecture is not None and self.meta["arch"] != self.architecture:
            raise ValueError(
                f"{self.path} holds a {self.meta['arch']} network, not the {self.architecture} "
                f"network of planner '{self.name}' (use --planner learned to run any checkpoint)"
            )
        self.selection = selection
        self.top = top
        self.width_scale = float(width_scale)

    def maps(self, depth: np.ndarray):
        """The smoothed grasp maps of a depth image (H, W), metres (see ``GraspMaps``)."""
        from graspbench.learning.checkpoint import predict

        return predict(self.model, self.meta, depth).widened(self.width_scale)

    def plan(self, observation: Observation, rng: np.random.Generator) -> list[Grasp]:
        """The best grasps of the observation's depth image, best first."""
        maps = self.maps(observation.depth)
        return select_grasps(maps, self.top, self.selection, rng)


class MLGSLPlanner(LearnedPlanner):
    """The paper's FCN trained with MLGSL on 2 labels per image (``models/mlgsl.pt``)."""

    name = "mlgsl"
    architecture = "fcn"
    default_checkpoint = DEFAULT_CHECKPOINTS["mlgsl"]
    default_width_scale = 1.15
    """Chosen on the validation images (see the model card): the smallest scale whose
    physical Top-1 equals the best of 1, 1.15, 1.3, 1.5 and 2."""


class GGCNN2Planner(LearnedPlanner):
    """GG-CNN2 trained with its image-wise MSE on 16 labels per image (``models/ggcnn2.pt``)."""

    name = "ggcnn2"
    architecture = "ggcnn2"
    default_checkpoint = DEFAULT_CHECKPOINTS["ggcnn2"]
    default_width_scale = 2.0
    """Chosen on the validation images as for ``mlgsl`` (see the model card)."""
