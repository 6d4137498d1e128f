graspbench experiment labels --data data/balanced-5k --workers 1 --seeds 2 --only fcn-pixmse-k16-all-sam_none --table results/losses-s2-claims.csv
