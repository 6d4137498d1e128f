graspbench experiment clutter --data data/balanced-5k --clutter-data data/clutter-500 --workers 2 --seeds 0,1,2 --table results/clutter-claims.csv
