#!/usr/bin/env bash
# Is stage 1 the bottleneck because it is short of training? The two-stage chain and the
# direct-RGB baseline again, with 3x the epochs (30 for stage 1, stage 2 and the baseline),
# on the same data as run.sh (run that first). Writes results/paper/longer/.
#   python3 -m uv run --frozen bash results/paper/longer.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
DATA=data/paper
TRAIN_SETTINGS="--set train_data=$DATA/train --set val_data=$DATA/val --set epochs=30 --set stage1_epochs=30"
for seed in 0 1 2; do
  for backbone in two-stage direct-rgb; do
    run=runs/paper-longer/$backbone-seed$seed
    [ -f $run/model.safetensors ] || rlnav train --fast --algo supervised --backbone $backbone \
      --seed $seed --out $run --resume $TRAIN_SETTINGS
    rlnav eval-offline $run --data $DATA/test > /dev/null
  done
done
rlnav paper-table runs/paper-longer --out results/paper/longer
