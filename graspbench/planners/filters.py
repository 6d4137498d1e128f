"""Grasp filters a real planner can apply: blocked finger footprints and failure memory.

Both read only what a real robot has: the depth image (m, along the optical axis of a
camera looking straight down), its intrinsics, the gripper's geometry and the outcomes
of its own attempts. Numpy only.

- :func:`footprint_blocked`: the fingers come down beside the grasp centre, each a
  FINGER_WIDTH_M x FINGER_THICKNESS_M pad just outside the opening. If the surface under
  either pad stands above the fingertips at the end of the descent (EPSILON_M below the
  centre's surface, or the table for flat objects), the finger lands on something before
  the grasp pose: the paper's greedy pick "avoids collisions" by skipping such grasps.
- :class:`FailureMemory`: a grasp that failed is not tried again at the same place while
  the depth image around it is unchanged (nothing moved there, so it would fail again).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from graspbench.grasp import Grasp
from graspbench.sim.execution import EPSILON_M
from graspbench.sim.gripper import FINGER_THICKNESS_M, FINGER_WIDTH_M, MAX_OPENING_M

FOOTPRINT_TOLERANCE_M = 0.003
"""Surface this far above the fingertips (m) blocks a pad: three sigmas of the sensor noise."""
FOOTPRINT_BLOCKED_SHARE = 0.2
"""A pad is blocked when this share of its pixels is (noise-spread readings are not)."""
MEMORY_RADIUS_PX = 5.0
"""A new grasp centred within this distance of a remembered failure repeats it (px), as
``report`` counts repeats."""
MEMORY_WINDOW_PX = 16
"""Half side of the depth window compared to decide whether a failure's place changed (px)."""
CHANGED_M = 0.01
"""A pixel whose depth moved further than this (m) has changed."""
CHANGED_SHARE = 0.25
"""A window with more than this share of changed pixels has changed: a failed grasp often
nudges its object a little, which leaves the place as bad as it was."""


def _pad_pixels(grasp: Grasp, metres_per_px: float, side: int) -> tuple[np.ndarray, np.ndarray]:
    """Sample points (u, v) px covering one finger pad's footprint (side +1 or -1)."""
    opening_px = min(grasp.width, MAX_OPENING_M / metres_per_px)
    thickness = FINGER_THICKNESS_M / metres_per_px
    half_width = FINGER_WIDTH_M / 2 / metres_per_px
    steps = max(2, math.ceil(thickness) + 1)
    along = np.linspace(opening_px / 2, opening_px / 2 + thickness, steps)
    across = np.linspace(-half_width, half_width, max(2, math.ceil(2 * half_width) + 1))
    axis = grasp.axis
    normal = np.array([-axis[1], axis[0]])
    t, s = np.meshgrid(along * side, across, indexing="ij")
    u = grasp.u + axis[0] * t + normal[0] * s
    v = grasp.v + axis[1] * t + normal[1] * s
    return u.ravel(), v.ravel()


def table_depth(depth: np.ndarray) -> float:
    """The farthest reading of a depth image (m): the table under a top-down camera; 0 if none."""
    return float(depth.max(initial=0.0))


def footprint_blocked(
    grasp: Grasp, depth: np.ndarray, fx: float, table: float | None = None
) -> bool:
    """Whether a finger pad lands on something above the grasp's fingertip height.

    Args:
        grasp: Image-space grasp (px, rad), its width the executed opening.
        depth: Depth image (H, W), metres along the optical axis (0: no reading).
        fx: Focal length (px).
        table: The table's depth (m; default :func:`table_depth`, passed in when many
            grasps of one image are checked).
    """
    height, width = depth.shape
    u0, v0 = grasp.pixel
    if not (0 <= u0 < width and 0 <= v0 < height):
        return False
    centre = float(depth[v0, u0])
    table = table_depth(depth) if table is None else table
    if centre <= 0 or table <= 0:
        return False
    # Fingertips end EPSILON_M below the centre's surface, or stop on the table.
    tip_depth = min(centre + EPSILON_M, table)
    for side in (1, -1):
        u, v = _pad_pixels(grasp, centre / fx, side)
        iu, iv = np.rint(u).astype(int), np.rint(v).astype(int)
        inside = (iu >= 0) & (iu < width) & (iv >= 0) & (iv < height)
        under = depth[iv[inside], iu[inside]]
        under = under[under > 0]
        if under.size and np.mean(under < tip_depth - FOOTPRINT_TOLERANCE_M) > (
            FOOTPRINT_BLOCKED_SHARE
        ):
            return True
    return False


@dataclass(frozen=True)
class _Failure:
    u: float
    v: float
    window: tuple[slice, slice]
    before: np.ndarray


class FailureMemory:
    """The failed grasps of the current trial or round, each with the depth around it.

    Call :meth:`seen` with each planned observation's depth before the attempt, then
    :meth:`record` with the attempt's grasp and success; :meth:`repeats` tells whether a
    new grasp would repeat a failure whose place has not changed since.
    """

    def __init__(self) -> None:
        self._failures: list[_Failure] = []
        self._depth: np.ndarray | None = None

    def clear(self) -> None:
        """Forget everything (a new trial or round)."""
        self._failures.clear()
        self._depth = None

    def seen(self, depth: np.ndarray) -> None:
        """The depth image (m) the next attempt was planned on."""
        self._depth = depth

    def record(self, grasp: Grasp, success: bool) -> None:
        """Remember a failed attempt (successes change the scene and need no memory)."""
        if success or self._depth is None:
            return
        height, width = self._depth.shape
        u0, v0 = grasp.pixel
        rows = slice(max(0, v0 - MEMORY_WINDOW_PX), min(height, v0 + MEMORY_WINDOW_PX + 1))
        cols = slice(max(0, u0 - MEMORY_WINDOW_PX), min(width, u0 + MEMORY_WINDOW_PX + 1))
        window = (rows, cols)
        self._failures.append(_Failure(grasp.u, grasp.v, window, self._depth[window].copy()))

    def unchanged(self, depth: np.ndarray) -> list[tuple[float, float]]:
        """Centres (u, v) px of the failures whose surroundings look as they did."""
        centres = []
        for failure in self._failures:
            now = depth[failure.window]
            valid = (now > 0) & (failure.before > 0)
            changed = np.abs(now - failure.before) > CHANGED_M
            if np.mean(changed & valid) <= CHANGED_SHARE:
                centres.append((failure.u, failure.v))
        return centres

    @staticmethod
    def repeats(grasp: Grasp, centres: list[tuple[float, float]]) -> bool:
        """Whether ``grasp`` is centred within MEMORY_RADIUS_PX of one of ``centres``."""
        return any(math.hypot(grasp.u - u, grasp.v - v) < MEMORY_RADIUS_PX for u, v in centres)
