graspbench experiment labels --data data/balanced-5k --workers 1 --seeds 0 --only fcn-mlgsl_log-k16-all-sam_none --table results/losses-s0-claims.csv
