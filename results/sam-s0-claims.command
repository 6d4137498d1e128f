graspbench experiment sam --data data/balanced-5k --workers 1 --seeds 0 --only fcn-mlgsl-k2-all-sam_up,fcn-mlgsl-k2-all-sam_all --table results/sam-s0-claims.csv
