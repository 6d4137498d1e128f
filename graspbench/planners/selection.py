"""From dense grasp maps to grasps: smoothing, local-maximum suppression, sampling.

Numpy and SciPy only. Maps are (H, W) in image frame: quality in [0, 1], cos 2phi,
sin 2phi, and width in pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from graspbench.grasp import MAX_WIDTH_PX, Grasp

SELECTIONS = ("peak", "sample")
QUALITY_SIGMA_PX = 2.0
"""Gaussian smoothing of the quality map before peaks are picked (as GG-CNN does)."""
PEAK_MIN_DISTANCE_PX = 4
"""Local maxima closer than this to a better one are suppressed."""
TOP_GRASPS = 5
"""Grasps a planner returns, best first (Top-5)."""
DEFAULT_WIDTH_SCALE = 1.0
"""Factor on the predicted width when a learned planner executes a grasp (1: as predicted)."""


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


def peak_pixels(quality: np.ndarray, k: int, min_distance: int = PEAK_MIN_DISTANCE_PX) -> list:
    """Up to ``k`` (row, col) local maxima of ``quality``, best first.

    A pixel is a peak if it is the maximum of its (2 min_distance + 1)^2 window; ties keep
    the first pixel in row-major order. With fewer peaks than ``k`` (a flat map), the best
    remaining pixels fill in.
    """
    size = 2 * min_distance + 1
    local = ndimage.maximum_filter(quality, size=size, mode="nearest")
    candidates = np.flatnonzero(quality.ravel() >= local.ravel())
    # Stable sort: equal qualities keep row-major order, so the choice is deterministic.
    order = candidates[np.argsort(-quality.ravel()[candidates], kind="stable")]
    chosen: list[tuple[int, int]] = []
    width = quality.shape[1]
    for flat in order:
        r, c = divmod(int(flat), width)
        if all(max(abs(r - r2), abs(c - c2)) >= min_distance for r2, c2 in chosen):
            chosen.append((r, c))
        if len(chosen) == k:
            return chosen
    for flat in np.argsort(-quality.ravel(), kind="stable"):
        r, c = divmod(int(flat), width)
        if (r, c) not in chosen:
            chosen.append((r, c))
        if len(chosen) == k:
            break
    return chosen


def select_grasps(
    maps: GraspMaps, k: int = TOP_GRASPS, selection: str = "peak", rng=None
) -> list[Grasp]:
    """The planner's grasps from its maps, best first.

    Args:
        maps: The smoothed predictions.
        k: Grasps to return.
        selection: ``peak`` (local maxima of the smoothed quality) or ``sample`` (pixels
            drawn without replacement with probability proportional to Q, the paper's
            sampling model), then sorted by quality.
        rng: The generator ``sample`` draws from.
    """
    if selection == "peak":
        pixels = peak_pixels(maps.quality, k)
    elif selection == "sample":
        if rng is None:
            raise ValueError("sampling grasps needs the planner's rng")
        weights = maps.quality.ravel()
        total = weights.sum()
        p = weights / total if total > 0 else None
        n = min(k, int((weights > 0).sum()) if total > 0 else weights.size)
        flat = rng.choice(weights.size, size=n, replace=False, p=p)
        flat = flat[np.argsort(-weights[flat], kind="stable")]
        pixels = [divmod(int(f), maps.quality.shape[1]) for f in flat]
    else:
        raise ValueError(f"unknown selection '{selection}': valid are {', '.join(SELECTIONS)}")
    return [maps.grasp_at(r, c) for r, c in pixels]
