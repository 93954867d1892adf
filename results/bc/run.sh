#!/usr/bin/env bash
# The earlier BC study (20 test episodes); results/bc/ now holds the bc suite's output
# (rlnav suite results/bc/suite.yaml). Kept because results/route/run.sh reads its runs/bc/.
# It made results/bc/ before the suite, from a clean checkout (CPU, 2 cores):
#   python3 -m pip install uv && python3 -m uv run --frozen bash results/bc/run.sh
# Behaviour cloning of the privileged expert with LeRobot (policies/bc.yaml, route task with the
# goal observation): 200 expert episodes per family (`rlnav data demos`), two backbones
# (two-stage frozen from the main job's supervised run of the same seed; direct-RGB from
# scratch), 3 seeds, corridor and mixed, without and with 3 DAgger rounds, then one
# `rlnav eval` per family beside the expert, straight, supervised and PPO (results/ppo/run.sh's
# runs, included when runs/ppo/ holds them) on the same 20 test episodes as results/ppo/. It took 2 h
# 10 min here (CI runs and tests beside it; the 24 trainings sum to 94 min).
# Every step is seeded; finished runs are skipped when it is run again.
set -euo pipefail
cd "$(dirname "$0")/../.."
source results/mkl-math.sh  # MKL's vector math, as these results were trained
SEEDS="${SEEDS:-0 1 2}"
FAMILIES="${FAMILIES:-corridor mixed}"
[ -f runs/quickstart/two-stage-seed0-1500x6/model.safetensors ] || rlnav compare --out runs/quickstart-mkl-math
for family in $FAMILIES; do
  rlnav data demos --expert privileged --family $family --episodes 200 --seed 0 --out data/demos/$family
done
for family in $FAMILIES; do
  for seed in $SEEDS; do
    for dagger in 0 3; do
      tag=$([ $dagger = 0 ] && echo bc || echo dagger)
      rlnav train --algo bc --backbone two-stage --seed $seed --resume \
        --out runs/bc/$family/two-stage-frozen-$tag-seed$seed \
        --set dataset=data/demos/$family --set backbone_mode=frozen \
        --set init_from=runs/quickstart/two-stage-seed$seed-1500x6 \
        --set steps=1500 --set eval_freq=500 --set dagger_rounds=$dagger \
        --set dagger_episodes=30 --set dagger_steps=300
      rlnav train --algo bc --backbone direct-rgb --seed $seed --resume \
        --out runs/bc/$family/direct-rgb-scratch-$tag-seed$seed \
        --set dataset=data/demos/$family --set steps=400 --set eval_freq=200 \
        --set eval_episodes=5 --set dagger_rounds=$dagger --set dagger_episodes=30 \
        --set dagger_steps=100
    done
  done
done
for family in $FAMILIES; do
  ppo=""
  [ -d runs/ppo/$family ] && ppo="runs/ppo/$family/two-stage-frozen-seed? runs/ppo/$family/direct-rgb-scratch-seed?"
  rlnav eval expert straight runs/quickstart/two-stage-seed{0,1,2}-1500x6 \
    runs/quickstart/direct-rgb-seed{0,1,2}-1500x6 $ppo runs/bc/$family/*-seed? \
    --family $family --task route --split test --episodes 20 --seed 0 --out results/bc/$family
done
rlnav curves runs/bc/*/*-seed? --metric success --out results/bc/learning_curves.png
rlnav curves runs/bc/*/*dagger-seed? --x round --out results/bc/dagger_rounds.png
