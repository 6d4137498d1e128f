graspbench experiment sam --data data/balanced-5k --workers 1 --seeds 0,1 --only fcn-mlgsl-k2-all-sam_down --table results/sam-down-claims.csv
