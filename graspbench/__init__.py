"""graspbench: a reproducible PyBullet benchmark for planar parallel-jaw grasp planners."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("graspbench")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0"

from graspbench.determinism import pin_load_time_dispatch

# Before numpy and torch load: their CPU dispatch is read from the environment then.
pin_load_time_dispatch()

import gymnasium  # noqa: E402

ENV_ID = "graspbench/PlanarGrasp-v0"
"""Gymnasium id of the planar grasping environment."""

if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="graspbench.envs.planar_grasp:PlanarGraspEnv")


def __getattr__(name: str):
    # graspbench.check_planner without importing the planners on every ``import graspbench``.
    if name == "check_planner":
        from graspbench.planners.check import check_planner

        return check_planner
    raise AttributeError(f"module 'graspbench' has no attribute '{name}'")
