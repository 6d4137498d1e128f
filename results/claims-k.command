graspbench experiment claims --labels-table results/k-claims.csv --clutter-table results/clutter-claims.csv --table results/claims-k.csv
