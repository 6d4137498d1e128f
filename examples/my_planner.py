"""A complete graspbench planner: grasp the highest point, across its shorter side.

Run it on a protocol with:

    graspbench run --planner examples.my_planner:HighestPointPlanner --protocol isolated

(from the repository root, or anywhere once this file's folder is importable).
"""

from __future__ import annotations

import math

import numpy as np

from graspbench.grasp import Grasp
from graspbench.planners import Observation

WINDOW_PX = 9
"""Side of the patch around the highest pixel whose shape decides the closing angle (px)."""
OPENING_PX = 40.0
"""Opening width of every grasp (px); the gripper opens at most 150 px at 128 px."""


class HighestPointPlanner:
    """Grasp the pixel nearest the camera, closing across the patch's narrow direction."""

    name = "highest-point"

    def plan(self, observation: Observation, rng: np.random.Generator) -> list[Grasp]:
        """One grasp at the highest point; ties between equal pixels are broken by ``rng``."""
        depth = observation.depth
        valid = np.where(depth > 0, depth, np.inf)  # 0 is a missing reading
        rows, cols = np.nonzero(valid == valid.min())
        pick = int(rng.integers(len(rows)))
        v, u = int(rows[pick]), int(cols[pick])
        half = WINDOW_PX // 2
        patch = valid[max(v - half, 0) : v + half + 1, max(u - half, 0) : u + half + 1]
        high = patch < patch.min() + 0.01  # pixels within 1 cm of the top
        ys, xs = np.nonzero(high)
        angle = 0.0
        if len(xs) > 2:
            # The top's long axis is the main direction of its pixels; close across it.
            cov = np.cov(np.stack([xs, -ys]).astype(float))
            major = np.linalg.eigh(cov)[1][:, -1]
            angle = math.atan2(major[1], major[0]) + math.pi / 2
            angle = (angle + math.pi / 2) % math.pi - math.pi / 2
        return [Grasp(float(u), float(v), angle, OPENING_PX)]
