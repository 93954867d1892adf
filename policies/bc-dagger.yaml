# The dagger suite's recipe (results/dagger: 0.72 and 0.55 with 10 rounds), the best camera-only
# recipe until results/demos measured more demonstrations (policies/bc-dagger-2000.yaml is the
# best now): behaviour cloning of the privileged expert with DAgger, from direct RGB trained
# from scratch, on 200 expert demos of corridor worlds. The bc recipe (policies/bc.yaml) with its
# budgets set as the suites ran them: 400 steps on the demos, then DAgger rounds of 30 episodes
# flown by the policy, labelled by the expert, 100 steps each.
#   rlnav data demos --family corridor --episodes 200 --seed 0 --out data/demos-corridor
#   rlnav train --algo bc --backbone direct-rgb --recipe policies/bc-dagger.yaml \
#       --set dataset=data/demos-corridor
dataset: ""               # demo dataset root from `rlnav data demos` (required: --set dataset=DIR)
backbone_mode: scratch    # scratch | finetune | frozen (the last two need init_from)
init_from: ""             # a finished supervised run whose backbone BC starts from
features_dim: 256         # backbone features (must match init_from's)
head_hidden: 64           # hidden units of the primitive head (0: linear)
use_goal: true            # read observation.goal (distance, bearing of the route 2 m ahead)
steps: 400                # optimiser steps on the demos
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
threads: 2                # torch threads (no data workers: frames are decoded once)
reproducible: true        # CPU-independent kernels (rlnav.core.torch_setup); --fast turns it off
