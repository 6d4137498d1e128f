"""Planners backed by a trained grasp network: ``mlgsl`` and ``ggcnn2``.

The network predicts dense maps from the depth image; grasps are the peaks of the
smoothed quality map (local-maximum suppression), best first, or with
``selection="sample"`` pixels drawn in proportion to Q (the paper's sampling model). Two
optional filters (``graspbench.planners.filters``) skip grasps a real robot can tell are
bad: ``footprint_filter`` those whose finger pads would land on something, and
``avoid_repeats`` a grasp at the place of a failure of this trial or round that has not
changed since.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from graspbench.grasp import Grasp
from graspbench.planners import Observation, Outcome
from graspbench.planners.filters import FailureMemory, footprints_blocked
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
FILTER_POOL = 32
"""Grasps drawn from the maps for the filters to choose from (best first)."""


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
        footprint_filter: Skip grasps whose finger pads land on something in the depth
            image above the fingertips' final height (None: the planner's default).
        avoid_repeats: Skip a grasp centred where an attempt of this trial or round failed
            while the depth image around it is unchanged (None: the planner's default).
    """

    name = "learned"
    architecture: str | None = None
    """The network this planner's name stands for (None: whatever the checkpoint holds)."""
    default_checkpoint: str | None = None
    default_width_scale: float = DEFAULT_WIDTH_SCALE
    default_footprint_filter = False
    default_avoid_repeats = True
    """On: paired on ``clutter`` it raised both planners' removals (docs/benchmark.md); an
    isolated trial's single attempt is the same grasp either way."""

    def __init__(
        self,
        model: str | Path | None = None,
        selection: str = "peak",
        top: int = TOP_GRASPS,
        threads: int | None = 1,
        width_scale: float | None = None,
        channels_last: bool | None = None,
        footprint_filter: bool | None = None,
        avoid_repeats: bool | None = None,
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
        self.footprint_filter = bool(
            self.default_footprint_filter if footprint_filter is None else footprint_filter
        )
        self.avoid_repeats = bool(
            self.default_avoid_repeats if avoid_repeats is None else avoid_repeats
        )
        self.memory = FailureMemory()

    def files(self) -> dict[str, str]:
        """The checkpoint this planner runs, by file name and SHA-256 prefix (16 hex digits).

        Recorded in a run's ``config.json``; a resume with another checkpoint is refused.
        """
        import hashlib

        digest = hashlib.sha256(self.path.read_bytes()).hexdigest()[:16]
        return {"checkpoint": self.path.name, "checkpoint_sha256": digest}

    def maps(self, depth: np.ndarray):
        """The smoothed grasp maps of a depth image (H, W), metres (see ``GraspMaps``)."""
        from graspbench.learning.checkpoint import predict

        return predict(self.model, self.meta, depth).widened(self.width_scale)

    def plan(self, observation: Observation, rng: np.random.Generator) -> list[Grasp]:
        """The best grasps of the observation's depth image, best first (filtered, if on)."""
        depth = observation.depth
        maps = self.maps(depth)
        if not (self.footprint_filter or self.avoid_repeats):
            return select_grasps(maps, self.top, self.selection, rng)
        pool = select_grasps(maps, max(self.top, FILTER_POOL), self.selection, rng)
        failed = self.memory.unchanged(depth) if self.avoid_repeats else []
        fresh = [g for g in pool if not FailureMemory.repeats(g, failed)]
        clear = fresh
        if self.footprint_filter:
            fx = float(observation.intrinsics["fx"])
            blocked = footprints_blocked(fresh, depth, fx)
            clear = [g for g, bad in zip(fresh, blocked, strict=True) if not bad]
        self.memory.seen(depth)
        # Nothing passes both: a fresh grasp before a repeat, the maps' best before nothing.
        return (clear or fresh or pool)[: self.top]

    def reset(self) -> None:
        """A new trial or round: forget the failures of the last one."""
        self.memory.clear()

    def observe(self, grasp: Grasp, outcome: Outcome) -> None:
        """Remember a failed grasp (with ``avoid_repeats``)."""
        if self.avoid_repeats:
            self.memory.record(grasp, outcome.success)


class MLGSLPlanner(LearnedPlanner):
    """The paper's FCN trained with MLGSL on 2 labels per image (``models/mlgsl.pt``)."""

    name = "mlgsl"
    architecture = "fcn"
    default_checkpoint = DEFAULT_CHECKPOINTS["mlgsl"]
    default_width_scale = 1.3
    """Chosen on the validation images (see the model card): the smallest scale whose
    physical Top-1 equals the best of 1, 1.15, 1.3, 1.5 and 2."""
    default_footprint_filter = True
    """On: paired on ``isolated`` household it won 3 points more (docs/benchmark.md)."""


class GGCNN2Planner(LearnedPlanner):
    """GG-CNN2 trained with its image-wise MSE on 16 labels per image (``models/ggcnn2.pt``)."""

    name = "ggcnn2"
    architecture = "ggcnn2"
    default_checkpoint = DEFAULT_CHECKPOINTS["ggcnn2"]
    default_width_scale = 2.0
    """Chosen on the validation images as for ``mlgsl`` (see the model card)."""
