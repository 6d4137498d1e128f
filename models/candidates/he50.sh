#!/bin/bash
# The recipe-v2 candidates (issue 18): He initialisation, at most 50 epochs (the paper's),
# stopped after 10 epochs without a better physical Top-1 on all 473 validation images;
# then the width scale by the shipped checkpoints' rule and the eight powered cells.
# Usage, from the repository root: models/candidates/he50.sh mlgsl|ggcnn2
# Every step resumes: training from models/candidates/NAME-he50.state.pt (committed between
# sittings), the sweep from runs/he50/NAME.scale, each cell with run --resume. The dataset
# is rebuilt by its command (its manifest hash must be 528b9f31cb4b906d).
set -euo pipefail
name=$1
case $name in
  mlgsl) opts=(--arch fcn --loss mlgsl --labels-per-image 2 --width-weight 100) ;;
  ggcnn2) opts=(--arch ggcnn2 --loss imgmse --labels-per-image 16) ;;
  *) echo "usage: $0 mlgsl|ggcnn2" >&2; exit 2 ;;
esac
gb=.venv/bin/graspbench
model=models/candidates/$name-he50.pt
mkdir -p runs/he50
[ -f data/balanced-5k/manifest.json ] || $gb dataset --scenes isolated --images 5000 \
  --objects train --seed 0 --recipe-fraction 0.5 --workers 2 --out data/balanced-5k
$gb train "${opts[@]}" --data data/balanced-5k --epochs 50 --patience 10 --init kaiming \
  --seed 0 --threads 1 --physical-val 1000 --out "$model" --resume
# Width scale: the smallest whose physical Top-1 on the validation images is the best.
for scale in 1.0 1.15 1.3 1.5 2.0; do
  grep -q "^$scale " "runs/he50/$name.scale" 2>/dev/null && continue
  won=$($gb evaluate --model "$model" --data data/balanced-5k --physical 1000 --samples 0 \
    --width-scale "$scale" | sed -n 's/^physical Top-1: the best grasp succeeded on \([0-9]*\)\/.*/\1/p')
  echo "$scale $won" >> "runs/he50/$name.scale"
done
chosen=$(sort -k2,2nr -k1,1n "runs/he50/$name.scale" | head -1 | cut -d' ' -f1)
echo "$name-he50: width scale $chosen"
for cell in isolated:household isolated:adversarial egad:egad clutter:household \
    pile:household packed:household vgn-pile:vgn-pile vgn-packed:vgn-packed; do
  protocol=${cell%%:*} objects=${cell##*:}
  $gb run --planner "$name" --model "$model" --width-scale "$chosen" --protocol "$protocol" \
    --objects "$objects" --out "results/candidates/$name-he50/$protocol-$objects" --resume
done
