#!/usr/bin/env bash
# Multi-frame fusion: for supervised, BC and PPO, each fusion (none, stack, late, gru) at K=3
# frames, direct-RGB and two-stage backbones, on corridor worlds; offline (supervised) and
# closed loop on the route and roam tasks, the same 20 test episodes as results/ppo, results/bc.
#
#   results/fusion/run.sh                                   # the whole study (3 seeds)
#   SEEDS=0 BACKBONES=direct-rgb results/fusion/run.sh      # what is committed so far
#
# Budgets are the ones results/ppo and results/bc use for the same backbone and mode, so a
# K=3 row is comparable with theirs. PPO's gru is RecurrentPPO (an LSTM state over the episode,
# one frame a step: frames=1); every other fusion reads windows of 3. Every run resumes.
# Time on 2 CPU cores: about 100 minutes per backbone and seed for direct-RGB (BC and PPO train
# the backbone on 3 frames a sample), plus 10 minutes of evaluation.
set -euo pipefail
cd "$(dirname "$0")/../.."
SEEDS="${SEEDS:-0 1 2}"
BACKBONES="${BACKBONES:-direct-rgb two-stage}"
FUSIONS="${FUSIONS:-none stack late gru}"
K=3
FAMILY=corridor
R=runs/fusion
for split_seed in "train 1500 0" "val 300 1" "test 600 2"; do
  set -- $split_seed
  [ -f data/fusion/$1/meta.json ] || rlnav data collect --family $FAMILY --split $1 \
    --frames $2 --seed $3 --window $K --out data/fusion/$1
done
[ -f data/demos/$FAMILY/meta/info.json ] || rlnav data demos --expert privileged \
  --family $FAMILY --episodes 200 --seed 0 --out data/demos/$FAMILY
for seed in $SEEDS; do
  [ -f runs/quickstart/two-stage-seed$seed-1500x6/model.safetensors ] || \
    [[ " $BACKBONES " != *" two-stage "* ]] || rlnav compare --out results/quickstart
  for b in $BACKBONES; do
    for f in $FUSIONS; do
      rlnav train --algo supervised --backbone $b --seed $seed --frames $K --fusion $f --resume \
        --out $R/supervised/$b-$f-seed$seed --set train_data=data/fusion/train \
        --set val_data=data/fusion/val --set epochs=6 --set stage1_epochs=6
      rlnav eval-offline $R/supervised/$b-$f-seed$seed --data data/fusion/test \
        --out results/fusion/offline/$b-$f-seed$seed
      if [ $b = two-stage ]; then  # frozen from the quickstart run, as results/bc
        rlnav train --algo bc --backbone $b --seed $seed --frames $K --fusion $f --resume \
          --out $R/bc/$b-$f-seed$seed --set dataset=data/demos/$FAMILY \
          --set backbone_mode=frozen --set init_from=runs/quickstart/$b-seed$seed-1500x6 \
          --set steps=1500 --set eval_freq=500
      else
        rlnav train --algo bc --backbone $b --seed $seed --frames $K --fusion $f --resume \
          --out $R/bc/$b-$f-seed$seed --set dataset=data/demos/$FAMILY \
          --set steps=400 --set eval_freq=200 --set eval_episodes=5
      fi
      pk=$([ $f = gru ] && echo 1 || echo $K)
      if [ $b = two-stage ]; then  # frozen from the quickstart run, as results/ppo
        rlnav train --algo ppo --backbone $b --seed $seed --frames $pk --fusion $f --resume \
          --out $R/ppo/$b-$f-seed$seed --set family=$FAMILY --set backbone_mode=frozen \
          --set init_from=runs/quickstart/$b-seed$seed-1500x6 \
          --set total_timesteps=30000 --set eval_freq=5000
      else
        rlnav train --algo ppo --backbone $b --seed $seed --frames $pk --fusion $f --resume \
          --out $R/ppo/$b-$f-seed$seed --set family=$FAMILY \
          --set total_timesteps=8192 --set eval_freq=2048
      fi
    done
  done
done
for task in route roam; do
  rlnav eval expert straight $R/*/*-seed? --family $FAMILY --task $task --split test \
    --episodes 20 --seed 0 --workers 2 --out results/fusion/$task
done
rlnav bench fusion --out results/fusion/latency.json
