graspbench experiment sam --data data/balanced-5k --workers 1 --seeds 0,1,2 --only fcn-mlgsl-k2-all-sam_none --table results/sam-claims.csv
