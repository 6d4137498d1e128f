graspbench experiment init --data data/balanced-5k --seeds 0,1,2 --done --table results/init-grid.csv
