"""The ``random`` planner: the honest floor every other planner must beat."""

from __future__ import annotations

import math

import numpy as np

from graspbench.grasp import MAX_WIDTH_PX, Grasp
from graspbench.planners import Observation
from graspbench.sim.gripper import MAX_OPENING_M

ABOVE_TABLE_M = 0.005
"""Pixels at least this much closer than the table (m) count as "above the table"."""
TABLE_PERCENTILE = 90
"""The table's depth is taken as this percentile of the image (most pixels are table)."""


class RandomPlanner:
    """A uniformly random pixel above the table, random angle, random opening.

    The width is uniform between 0 and the gripper's full opening at that pixel's depth;
    with nothing above the table, any pixel is drawn.
    """

    name = "random"

    def plan(self, observation: Observation, rng: np.random.Generator) -> list[Grasp]:
        """One random grasp (see the class docstring)."""
        depth = observation.depth
        table = float(np.percentile(depth, TABLE_PERCENTILE))
        rows, cols = np.nonzero((depth > 0) & (depth < table - ABOVE_TABLE_M))
        if len(rows) == 0:
            rows, cols = np.nonzero(np.ones_like(depth, dtype=bool))
        pick = int(rng.integers(len(rows)))
        row, col = int(rows[pick]), int(cols[pick])
        at = float(depth[row, col]) or table
        widest = min(MAX_OPENING_M * observation.intrinsics["fx"] / at, MAX_WIDTH_PX)
        return [
            Grasp(
                u=float(col),
                v=float(row),
                angle=float(rng.uniform(-math.pi / 2, math.pi / 2)),
                width=float(rng.uniform(0.0, widest)),
                quality=0.0,
            )
        ]
