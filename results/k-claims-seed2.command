graspbench experiment labels --data data/balanced-5k --seeds 2 --only fcn-mlgsl-k2-all-sam_none,fcn-imgmse-k2-all-sam_none,fcn-mlgsl-k16-all-sam_none --table results/k-claims-seed2.csv
