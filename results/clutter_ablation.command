graspbench experiment clutter --data data/balanced-5k --clutter-data data/clutter-500 --workers 2 --epochs 30 --init pytorch --patience 0 --seeds 0 --sim-protocol clutter-paper
