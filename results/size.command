graspbench experiment size --data data/size-128 --size-data data/size-300 --seeds 0 --workers 1
