graspbench experiment labels --data data/balanced-5k --workers 1 --seeds 0,1,2 --only fcn-mlgsl_log-k16-all-sam_none --table results/mlgsl-log-claims.csv
