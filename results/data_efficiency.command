graspbench experiment labels --data data/balanced-5k --workers 2 --init pytorch --scale-images 100 --widths 1,1.15,1.3,1.5,2 --epochs 3 --patience 0 --seeds 0 --sim-protocol isolated-paper
