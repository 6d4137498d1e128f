"""Simulated grasp datasets: labelling by execution, generation, storage."""
