graspbench experiment labels --data data/balanced-5k --workers 2 --seeds 0,1,2 --only fcn-mlgsl-k16-n1000-sam_none,fcn-imgmse-k16-n1000-sam_none --table results/n1000-claims.csv
