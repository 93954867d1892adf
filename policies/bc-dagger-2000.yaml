# The best camera-only recipe measured (results/demos, docs/scaling.md): behaviour cloning of
# the privileged expert from direct RGB trained from scratch, on 2,000 expert demos of corridor
# worlds (which fly mixed worlds better than mixed demos do, results/bc), 4,000 steps (about two
# passes), then 10 DAgger rounds of 30 episodes flown by the policy and labelled by the expert,
# 100 steps each. Its final policy (checkpoints/last/pretrained_model, not the run's validation
# best: 5 validation episodes picked a checkpoint from before the first DAgger round in both
# seeds measured; a suite flies it with `fly: last`) flew 0.91 [0.87, 0.95] success in corridor
# and 0.78 [0.73, 0.83] in mixed test worlds (route task, 200 episodes a family, 2 seeds); plain
# BC on the same demos at its last checkpoint 0.90 and 0.76 (the rounds' share is inside the
# paired intervals). A run took 28 min here (one thread, as the suite trained them, two runs at
# once on 2 cores).
#   rlnav data demos --family corridor --episodes 2000 --seed 0 --out data/demos-corridor-2000
#   rlnav train --algo bc --backbone direct-rgb --recipe policies/bc-dagger-2000.yaml \
#       --set dataset=data/demos-corridor-2000 --out runs/bc-dagger-2000
#   rlnav eval runs/bc-dagger-2000/checkpoints/last/pretrained_model --family corridor
dataset: ""               # demo dataset root from `rlnav data demos` (required: --set dataset=DIR)
backbone_mode: scratch    # scratch | finetune | frozen (the last two need init_from)
init_from: ""             # a finished supervised run whose backbone BC starts from
features_dim: 256         # backbone features (must match init_from's)
head_hidden: 64           # hidden units of the primitive head (0: linear)
use_goal: true            # read observation.goal (distance, bearing of the route 2 m ahead)
steps: 4000               # optimiser steps on the demos
batch_size: 64
lr: 0.001                 # AdamW peak rate (cosine decay after warmup_steps)
weight_decay: 0.0001
warmup_steps: 50
label_smoothing: 0.0
flip: true                # mirror images, negate the goal bearing, action k -> 4 - k
eval_freq: 200            # steps between closed-loop validation evaluations (0: at the end)
eval_episodes: 5
dagger_rounds: 10         # DAgger: rounds of (fly the policy, the expert labels, train on)
dagger_episodes: 30       # episodes flown per round
dagger_steps: 100         # optimiser steps after each round
frames: 1                 # frames per decision K: LeRobot delta_timestamps windows, one decision apart
fusion: none              # none | stack | late | gru: how the K frames' features are joined
threads: 1                # torch threads, as the measured runs had (no data workers)
reproducible: true        # CPU-independent kernels (rlnav.core.torch_setup); --fast turns it off
