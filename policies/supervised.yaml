# Recipe for `rlnav train --algo supervised` (the paper's training: stage 1 on RGB -> depth and
# normals; stage 2 on true depth and normals with horizontal-flip augmentation; the baselines
# with the same settings). Keys: see rlnav/algos/supervised/, SupervisedConfig.
epochs: 12            # stage 2 / classifier epochs
stage1_epochs: 12     # stage 1 epochs (two-stage backbones)
batch_size: 64
lr: 0.001
weight_decay: 0.0001
flip: true            # horizontal flips: image mirrored, normal x negated, label k -> 4-k
features_dim: 256
goal: false           # the route task: the classifier reads the goal observation (needs
                      # datasets with `goal`, which `rlnav data collect` records)
goal_weight: 0.0      # the label's goal term (CostParams.goal_weight); 0 is the paper's label
threads: 2            # torch threads
frames: 1             # frames per decision: windows of the last `frames` frames (datasets
                      # collected with --window >= frames)
fusion: none          # none | stack | late | gru (rlnav/perception/fusion.py)
# Datasets: collected on first use with `rlnav data collect` settings below if missing.
train_data: data/mixed-train
val_data: data/mixed-val
family: mixed
train_frames: 6000
val_frames: 1000
data_seed: 0
