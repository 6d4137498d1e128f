"""Simulation: the PyBullet world, the gripper, the depth camera, objects, scenes, execution."""

from graspbench.sim._quiet import c_output_silenced

with c_output_silenced():
    import pybullet  # noqa: F401  (prints its build time on first import)
