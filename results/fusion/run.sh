#!/usr/bin/env bash
# Multi-frame fusion: for supervised, BC and PPO, `none` against stack, late and gru at K=3
# frames, direct-RGB and two-stage backbones, on corridor worlds; offline (supervised) and
# closed loop on the route and roam tasks, on the 20 test episodes of results/ppo, results/bc.
#
#   results/fusion/run.sh                            # the whole study
#   SEEDS=0 BACKBONES=direct-rgb results/fusion/run.sh   # one slice of it
#   EVAL=0 SEEDS="1 2" results/fusion/run.sh            # train only, no closed loop
#
# Time on 2 quiet CPU cores, measured piece by piece (2026-12-18; README "Multi-frame fusion"):
# the data and seed 0 of both backbones 57.5 min in one go from a fresh clone, direct-RGB seeds
# 1 and 2 27 min with their controls, two-stage seeds 1 and 2 about 48 min, the closed loops
# 8 min (direct-RGB) and 17.5 min (two-stage), the latency bench 2 min: about 2 h 40 min.
# Beside other work the same pieces take two to five times as long.
#
# Design. Per backbone and seed, the supervised `none` run (trained from scratch on windows of
# K frames, of which it reads the newest) is the perception every other run of that backbone
# and seed starts from, frozen: the supervised heads (`none` again, as the control, and the
# fused ones), and every BC and PPO run. So the
# four fusions see the same per-frame features and differ in the history they are given alone.
# Stage 1 (seed 0): all four fusions of every algo and backbone. Stage 2 (seeds 1 and 2): `none`
# and the fusion that scored best on seed 0's *validation* (best_fusion.py; test episodes are
# never used to choose). PPO's slot for gru is RecurrentPPO, `recurrent: lstm` (an LSTM state
# over the episode, one frame a step); every other fusion reads windows of K. Every step is seeded; finished runs are skipped.
set -euo pipefail
cd "$(dirname "$0")/../.."
source results/mkl-math.sh  # MKL's vector math, as these results were trained
SEEDS="${SEEDS:-0 1 2}"
BACKBONES="${BACKBONES:-direct-rgb two-stage}"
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
  for b in $BACKBONES; do
    src=$R/supervised/$b-none-seed$seed  # the perception of this backbone and seed
    if [ $seed = 0 ]; then fusions="none stack late gru"; fi
    for algo in supervised bc ppo; do
      [ $seed = 0 ] || fusions="none $(python3 results/fusion/best_fusion.py $algo $b)"
      for f in $fusions; do
        out=$R/$algo/$b-$f-seed$seed
        frozen=(--set backbone_mode=frozen --set init_from=$src)
        case $algo in
          supervised)
            # `none` twice: the perception itself (from scratch, $src) and, like every fused
            # head, a fresh head trained on it frozen ($b-none-frozen-*), the like-for-like
            # control: otherwise a fused head would differ from `none` in its training too.
            names=$([ $f = none ] && echo "$b-none $b-none-frozen" || echo "$b-$f")
            for name in $names; do
              out=$R/$algo/$name-seed$seed
              opts=("${frozen[@]}")
              [ $name = $b-none ] && opts=()
              rlnav train --algo supervised --backbone $b --seed $seed --frames $K --fusion $f \
                --resume --out $out --set train_data=data/fusion/train \
                --set val_data=data/fusion/val --set epochs=6 --set stage1_epochs=6 "${opts[@]}"
              off=results/fusion/offline/$name-seed$seed
              [ -f $off/eval_test.json ] || rlnav eval-offline $out --data data/fusion/test \
                --out $off
            done ;;
          bc)
            rlnav train --algo bc --backbone $b --seed $seed --frames $K --fusion $f --resume \
              --out $out --set dataset=data/demos/$FAMILY --set steps=1500 --set eval_freq=500 \
              "${frozen[@]}" ;;
          ppo)
            # PPO has no window GRU: its slot is RecurrentPPO, `recurrent: lstm` (called fusion
            # gru when these results were made; such runs load and are labelled lstm)
            if [ $f = gru ]; then shape=(--set recurrent=lstm); else shape=(--frames $K --fusion $f); fi
            rlnav train --algo ppo --backbone $b --seed $seed "${shape[@]}" --resume \
              --out $out --set family=$FAMILY --set total_timesteps=15000 --set eval_freq=5000 \
              "${frozen[@]}" ;;
        esac
      done
    done
  done
done
[ "${EVAL:-1}" = 1 ] || exit 0  # EVAL=0: train only (the closed loop of all seeds comes later)
for b in $BACKBONES; do  # one table per backbone and task, every algo, fusion and seed in it
  for task in route roam; do
    rlnav eval expert straight $R/*/$b-*-seed? --family $FAMILY --task $task --split test \
      --episodes 20 --seed 0 --workers 2 --out results/fusion/$task/$b
  done
done
[ -f results/fusion/latency.json ] || rlnav bench fusion --out results/fusion/latency.json
