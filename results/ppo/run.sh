#!/usr/bin/env bash
# Reproduces results/ppo/ from a clean checkout (CPU, 2 cores):
#   python3 -m pip install uv && python3 -m uv run --frozen bash results/ppo/run.sh
# PPO (stable-baselines3, policies/ppo.yaml, route task with the goal observation) with two
# backbones, 3 seeds, on corridor and mixed worlds, against random, straight, the privileged
# route follower and expert, and the supervised runs of the main job, on the same 20 test
# episodes per family. The supervised runs (runs/quickstart/*) come from `rlnav compare`; it is
# run first when they are missing. Frozen two-stage (initialised from the supervised two-stage run
# of the same seed) trains 30,000 env steps (about 7 min here), direct-RGB from scratch 8,192
# (about 4.5 min: its updates cost 24 s each against the frozen head's 0.1 s). It took 87 minutes
# in all on 2 cores, with other work running beside it.
# Every step is seeded; finished runs are skipped when it is run again.
set -euo pipefail
cd "$(dirname "$0")/../.."
source results/mkl-math.sh  # MKL's vector math, as these results were trained
SEEDS="0 1 2"
FAMILIES="corridor mixed"
for seed in $SEEDS; do
  for b in two-stage direct-rgb; do
    [ -f runs/quickstart/$b-seed$seed-1500x6/model.safetensors ] || rlnav compare --out runs/quickstart-mkl-math
  done
done
for family in $FAMILIES; do
  for seed in $SEEDS; do
    rlnav train --algo ppo --backbone two-stage --seed $seed --resume \
      --out runs/ppo/$family/two-stage-frozen-seed$seed \
      --set family=$family --set backbone_mode=frozen \
      --set init_from=runs/quickstart/two-stage-seed$seed-1500x6 \
      --set total_timesteps=30000 --set eval_freq=5000
    rlnav train --algo ppo --backbone direct-rgb --seed $seed --resume \
      --out runs/ppo/$family/direct-rgb-scratch-seed$seed \
      --set family=$family --set total_timesteps=8192 --set eval_freq=2048
    # added 2026-12-15 (results/route/ only): the frozen head on the supervised direct-RGB run
    rlnav train --algo ppo --backbone direct-rgb --seed $seed --resume \
      --out runs/ppo/$family/direct-rgb-frozen-seed$seed \
      --set family=$family --set backbone_mode=frozen \
      --set init_from=runs/quickstart/direct-rgb-seed$seed-1500x6 \
      --set total_timesteps=30000 --set eval_freq=5000
  done
done
for family in $FAMILIES; do
  rlnav eval random straight route-follower expert \
    runs/quickstart/two-stage-seed{0,1,2}-1500x6 runs/quickstart/direct-rgb-seed{0,1,2}-1500x6 \
    runs/ppo/$family/two-stage-frozen-seed{0,1,2} runs/ppo/$family/direct-rgb-scratch-seed{0,1,2} \
    --family $family --task route --split test --episodes 20 --seed 0 --out results/ppo/$family
done
rlnav curves runs/ppo/*/*-seed? --out results/ppo/learning_curves.png
rlnav curves runs/ppo/*/*-seed? --metric route_progress --out results/ppo/learning_curves_progress.png
