graspbench experiment labels --data data/balanced-5k --workers 2 --init pytorch
