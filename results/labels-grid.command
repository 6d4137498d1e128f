graspbench experiment labels --data data/balanced-5k --seeds 0,1,2 --done --table results/labels-grid.csv
