#!/usr/bin/env bash
# Reproduces results/paper/ from a clean checkout (CPU, about 31 minutes on 2 cores):
#   python3 -m pip install uv && python3 -m uv run --frozen bash results/paper/run.sh
# Every step is seeded; finished steps are skipped when it is run again. The committed table was
# trained before rlnav had its reproducible mode, so the script trains with --fast (oneDNN on) to
# give the same digits on the machine kind that made them; drop --fast for weights that do not
# depend on the CPU (about 3x the training time; docs/reproducibility.md).
set -euo pipefail
cd "$(dirname "$0")/../.."
SEEDS="0 1 2"
BACKBONES="two-stage two-stage-depth direct-rgb oracle"
DATA=data/paper
TRAIN_SETTINGS="--set train_data=$DATA/train --set val_data=$DATA/val --set epochs=10 --set stage1_epochs=10"

[ -d $DATA/train ] || rlnav data collect --family mixed --split train --frames 4000 --seed 0 --out $DATA/train
[ -d $DATA/val ] || rlnav data collect --family mixed --split val --frames 800 --seed 1 --out $DATA/val
[ -d $DATA/test ] || rlnav data collect --family mixed --split test --frames 2000 --seed 2 --out $DATA/test

for seed in $SEEDS; do
  for backbone in $BACKBONES; do
    run=runs/paper/$backbone-seed$seed
    [ -f $run/model.safetensors ] || rlnav train --fast --algo supervised --backbone $backbone \
      --seed $seed --out $run --resume $TRAIN_SETTINGS
  done
done
if [ "${1:-}" != "--train-only" ]; then
  for seed in $SEEDS; do
    for backbone in $BACKBONES; do
      rlnav eval-offline runs/paper/$backbone-seed$seed --data $DATA/test
    done
    rlnav eval-offline random --seed $seed --data $DATA/test --out runs/paper/random-seed$seed
  done
  rlnav paper-table runs/paper --out results/paper
  for run in two-stage-seed0 direct-rgb-seed0 oracle-seed0; do
    cp runs/paper/$run/confusion_test.png results/paper/${run}_confusion.png
  done
  cp runs/paper/two-stage-seed0/examples_test.png results/paper/two-stage-seed0_examples.png
fi
