#!/usr/bin/env bash
# Reproduces results/route/ from a clean checkout (CPU, 2 cores):
#   python3 -m pip install uv && python3 -m uv run --frozen bash results/route/run.sh
# The route task's leaderboard: every algo on the same 60 test episodes per family (corridor,
# mixed), route task, 95% intervals over test worlds and training seeds.
# - supervised, the paper's label (the main job's runs: 1,500 mixed frames, 6 epochs);
# - supervised + goal: the same data and settings, the classifier also reads the goal
#   observation and the label adds the cost label's goal term (goal_weight 1);
# - PPO and BC / BC+DAgger: results/ppo/run.sh's and results/bc/run.sh's runs (run those first;
#   rows whose runs are missing are left out);
# - random, straight, the privileged route follower and expert.
# Episodes are flown by 2 worker processes (`--workers 2`; the numbers do not depend on it).
# Every step is seeded; finished runs are skipped when it is run again.
set -euo pipefail
cd "$(dirname "$0")/../.."
source results/mkl-math.sh  # MKL's vector math, as these results were trained
SEEDS="0 1 2"
[ -f runs/quickstart/two-stage-seed0-1500x6/model.safetensors ] || rlnav compare --out runs/quickstart-mkl-math
for seed in $SEEDS; do
  for b in two-stage direct-rgb; do
    rlnav train --algo supervised --backbone $b --seed $seed --resume \
      --out runs/goal/$b-seed$seed-1500x6 \
      --set goal=true --set goal_weight=1.0 --set epochs=6 --set stage1_epochs=6 \
      --set train_frames=1500 --set val_frames=300 \
      --set train_data=data/goal-1500/train --set val_data=data/goal-1500/val
  done
done
for family in corridor mixed; do
  learned=""
  for pattern in runs/quickstart/{two-stage,direct-rgb}-seed?-1500x6 runs/goal/*-seed?-1500x6 \
      runs/ppo/$family/*-seed? runs/bc/$family/*-seed?; do
    [ -f "$pattern/config.json" ] && learned="$learned $pattern"
  done
  rlnav eval random straight route-follower expert $learned \
    --family $family --task route --split test --episodes 60 --seed 0 --workers 2 \
    --out results/route/$family
done
# A heavier goal term (goal_weight 10 changes 30% of the training labels; weight 1 changed 10%),
# direct-RGB only, on the same episodes (results/route/goal10-*/).
for seed in $SEEDS; do
  rlnav train --algo supervised --backbone direct-rgb --seed $seed --resume \
    --out runs/goal10/direct-rgb-seed$seed-1500x6 \
    --set goal=true --set goal_weight=10.0 --set epochs=6 --set stage1_epochs=6 \
    --set train_frames=1500 --set val_frames=300 \
    --set train_data=data/goal-1500/train --set val_data=data/goal-1500/val
done
for family in corridor mixed; do
  rlnav eval straight runs/goal10/direct-rgb-seed?-1500x6 \
    --family $family --task route --split test --episodes 60 --seed 0 --workers 2 \
    --out results/route/goal10-$family
done
