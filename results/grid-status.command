for name in labels sam init; do echo "## experiment $name"; echo; graspbench experiment $name --data data/balanced-5k --status; echo; done > results/grid-status.md
