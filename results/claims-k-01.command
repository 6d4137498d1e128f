graspbench experiment claims --labels-table results/k-claims-01.csv --table results/claims-k-01.csv
