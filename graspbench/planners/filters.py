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


def table_depth(depth: np.ndarray) -> float:
    """The farthest reading of a depth image (m): the table under a top-down camera; 0 if none.

    With sensor noise this lies a few millimetres beyond the table's mean, which makes the
    footprint check strict where the fingertips stop on the table (objects under 1 cm
    tall): the filter was measured so; a robust table estimate would change outcomes and
    must be measured before it replaces this one.
    """
    return float(depth.max(initial=0.0))


def _linspace(start: np.ndarray, stop: np.ndarray, num: int) -> np.ndarray:
    """Rows of ``np.linspace(start[i], stop[i], num)``, computed as NumPy computes each."""
    step = (stop - start) / (num - 1)
    rows = np.arange(num, dtype=float)[None, :] * step[:, None] + start[:, None]
    rows[:, -1] = stop
    return rows


def footprints_blocked(
    grasps: list[Grasp], depth: np.ndarray, fx: float, table: float | None = None
) -> list[bool]:
    """Whether a finger pad of each grasp lands on something above its fingertip height.

    Each pad is sampled on a grid (a point per pixel step, at least 2 x 2) over its
    FINGER_THICKNESS_M x FINGER_WIDTH_M footprint just outside the opening. A pad is
    blocked when more than FOOTPRINT_BLOCKED_SHARE of its readings stand FOOTPRINT_TOLERANCE_M
    above the fingertips' final height: EPSILON_M below the centre's surface, or the table.

    Args:
        grasps: Image-space grasps (px, rad), their widths the executed openings.
        depth: Depth image (H, W), metres along the optical axis (0: no reading).
        fx: Focal length (px).
        table: The table's depth (m; default :func:`table_depth`).
    """
    height, width = depth.shape
    table = table_depth(depth) if table is None else table
    blocked = [False] * len(grasps)
    groups: dict[tuple[int, int], list[tuple[int, Grasp, float]]] = {}
    for i, grasp in enumerate(grasps):
        u0, v0 = grasp.pixel
        if not (0 <= u0 < width and 0 <= v0 < height):
            continue
        centre = float(depth[v0, u0])
        if centre <= 0 or table <= 0:
            continue
        metres_per_px = centre / fx
        thickness = FINGER_THICKNESS_M / metres_per_px
        half_width = FINGER_WIDTH_M / 2 / metres_per_px
        shape = (max(2, math.ceil(thickness) + 1), max(2, math.ceil(2 * half_width) + 1))
        groups.setdefault(shape, []).append((i, grasp, centre))
    for (steps, lines), members in groups.items():
        index = [i for i, _, _ in members]
        centres = np.array([c for _, _, c in members])
        scale = centres / fx  # metres per pixel at each centre
        opening = np.minimum([g.width for _, g, _ in members], MAX_OPENING_M / scale)
        pad_thickness = FINGER_THICKNESS_M / scale
        pad_half_width = FINGER_WIDTH_M / 2 / scale
        along = _linspace(opening / 2, opening / 2 + pad_thickness, steps)
        across = _linspace(-pad_half_width, pad_half_width, lines)
        angles = [g.angle for _, g, _ in members]
        axis_u = np.array([math.cos(a) for a in angles])
        axis_v = np.array([-math.sin(a) for a in angles])
        centre_u = np.array([g.u for _, g, _ in members])
        centre_v = np.array([g.v for _, g, _ in members])
        # Fingertips end EPSILON_M below the centre's surface, or stop on the table; the
        # threshold is compared in the image's precision, as a Python float would be.
        tip = np.minimum(centres + EPSILON_M, table)
        threshold = (tip - FOOTPRINT_TOLERANCE_M).astype(depth.dtype)
        for side in (1, -1):
            t = (along * side)[:, :, None]  # (grasps, along, across)
            s = across[:, None, :]
            u = centre_u[:, None, None] + axis_u[:, None, None] * t + (-axis_v)[:, None, None] * s
            v = centre_v[:, None, None] + axis_v[:, None, None] * t + axis_u[:, None, None] * s
            iu, iv = np.rint(u).astype(int), np.rint(v).astype(int)
            inside = (iu >= 0) & (iu < width) & (iv >= 0) & (iv < height)
            under = np.where(
                inside, depth[np.clip(iv, 0, height - 1), np.clip(iu, 0, width - 1)], 0
            )
            read = inside & (under > 0)
            high = read & (under < threshold[:, None, None])
            counts = read.reshape(len(members), -1).sum(axis=1)
            highs = high.reshape(len(members), -1).sum(axis=1)
            for k, i in enumerate(index):
                if counts[k] and highs[k] / counts[k] > FOOTPRINT_BLOCKED_SHARE:
                    blocked[i] = True
    return blocked


def footprint_blocked(
    grasp: Grasp, depth: np.ndarray, fx: float, table: float | None = None
) -> bool:
    """Whether a finger pad of ``grasp`` lands on something (see :func:`footprints_blocked`)."""
    return footprints_blocked([grasp], depth, fx, table)[0]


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
