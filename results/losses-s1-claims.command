graspbench experiment labels --data data/balanced-5k --workers 1 --seeds 1 --only fcn-pixmse-k16-all-sam_none --table results/losses-s1-claims.csv
