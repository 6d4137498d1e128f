graspbench experiment labels --data data/balanced-5k --workers 2 --init pytorch --epochs 3 --patience 0 --seeds 0 --sim-protocol isolated-paper
