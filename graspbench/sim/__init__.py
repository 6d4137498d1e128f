"""Simulation: the PyBullet world, the gripper, the depth camera, objects, scenes, execution."""
