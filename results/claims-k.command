graspbench experiment claims --labels-table results/k-claims.csv --labels-table results/k-claims-seed2.csv --table results/claims-k.csv
