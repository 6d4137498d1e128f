"""Gymnasium environments."""

from graspbench.envs.planar_grasp import PlanarGraspEnv

__all__ = ["PlanarGraspEnv"]
