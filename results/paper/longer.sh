#!/usr/bin/env bash
# Is stage 1 the bottleneck because it is short of training? The two-stage chain and the
# direct-RGB baseline again, with 3x the epochs (30 for stage 1, stage 2 and the baseline),
# on the data the paper suite trains on (the same collections: 4,000 mixed train frames of seed
# 0, 800 val of seed 1, 2,000 test of seed 2). Writes results/paper/longer/.
#   python3 -m uv run --frozen bash results/paper/longer.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
DATA=data/paper
[ -d $DATA/train ] || rlnav data collect --family mixed --split train --frames 4000 --seed 0 --out $DATA/train
[ -d $DATA/val ] || rlnav data collect --family mixed --split val --frames 800 --seed 1 --out $DATA/val
[ -d $DATA/test ] || rlnav data collect --family mixed --split test --frames 2000 --seed 2 --out $DATA/test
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
