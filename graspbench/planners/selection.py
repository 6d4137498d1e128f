"""From dense grasp maps to grasps: smoothing, local-maximum suppression, sampling.

Numpy and SciPy only. Maps are (H, W) in image frame: quality in [0, 1], cos 2phi,
sin 2phi, and width in pixels.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from graspbench.grasp import Grasp
from graspbench.maps import GraspMaps

SELECTIONS = ("peak", "sample")
PEAK_MIN_DISTANCE_PX = 4
"""Local maxima closer than this to a better one are suppressed."""
TOP_GRASPS = 5
"""Grasps a planner returns, best first (Top-5)."""
DEFAULT_WIDTH_SCALE = 1.0
"""Factor on the predicted width when a learned planner executes a grasp (1: as predicted)."""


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
