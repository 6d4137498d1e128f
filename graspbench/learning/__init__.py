"""Learning: grasp-map networks, the paper's losses, datasets for training, training loops."""
