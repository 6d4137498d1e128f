"""graspbench: a reproducible PyBullet benchmark for planar parallel-jaw grasp planners."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("graspbench")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0"

import gymnasium

ENV_ID = "graspbench/PlanarGrasp-v0"
"""Gymnasium id of the planar grasping environment."""

if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="graspbench.envs.planar_grasp:PlanarGraspEnv")
