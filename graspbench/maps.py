"""Dense grasp maps: a network's per-pixel prediction, shared by learning and planning."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from graspbench.grasp import MAX_WIDTH_PX, Grasp

QUALITY_SIGMA_PX = 2.0
"""Gaussian smoothing of the quality map before peaks are picked (as GG-CNN does)."""


@dataclass(frozen=True)
class GraspMaps:
    """Dense predictions for one image (each (H, W), image frame).

    Attributes:
        quality: Grasp quality in [0, 1].
        angle: Closing-axis angle (rad, [-pi/2, pi/2], anticlockwise in the image).
        width: Opening width (px).
    """

    quality: np.ndarray
    angle: np.ndarray
    width: np.ndarray

    @classmethod
    def from_network(
        cls, quality: np.ndarray, cos2: np.ndarray, sin2: np.ndarray, width_px: np.ndarray
    ) -> GraspMaps:
        """Maps from raw network outputs (quality already in [0, 1]).

        Only the quality is smoothed. Angle and width are read at the chosen pixel itself:
        losses that supervise labelled pixels only (MLGSL, PixMSE) leave these maps
        unconstrained elsewhere, and smoothing would mix those values in.
        """
        maps = (quality, cos2, sin2, width_px)
        if not all(np.isfinite(m).all() for m in maps):
            raise ValueError("the network produced non-finite grasp maps (NaN or inf)")
        q = ndimage.gaussian_filter(quality.astype(np.float64), QUALITY_SIGMA_PX, mode="nearest")
        return cls(
            quality=np.clip(q, 0.0, 1.0),
            angle=0.5 * np.arctan2(sin2.astype(np.float64), cos2.astype(np.float64)),
            width=np.clip(width_px.astype(np.float64), 0.0, MAX_WIDTH_PX),
        )

    def widened(self, scale: float) -> GraspMaps:
        """The same maps with every width multiplied by ``scale`` (clipped to the range).

        Labels are tight (the pads just clear the object); a regressed width is their mean,
        so a planner may open wider than predicted to tolerate its error.
        """
        if not scale > 0:
            raise ValueError(f"width scale must be positive, got {scale}")
        if scale == 1.0:
            return self
        width = np.clip(self.width * scale, 0.0, MAX_WIDTH_PX)
        return GraspMaps(quality=self.quality, angle=self.angle, width=width)

    def grasp_at(self, row: int, col: int) -> Grasp:
        """The predicted grasp centred on pixel (row, col)."""
        angle = float(np.clip(self.angle[row, col], -math.pi / 2, math.pi / 2))
        return Grasp(
            u=float(col),
            v=float(row),
            angle=angle,
            width=float(self.width[row, col]),
            quality=float(self.quality[row, col]),
        )
