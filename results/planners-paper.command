graspbench experiment planners --data data/balanced-5k --workers 2 --init pytorch
