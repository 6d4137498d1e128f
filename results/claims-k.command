graspbench experiment claims --labels-table results/k-claims.csv --table results/claims-k.csv
