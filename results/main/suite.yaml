# The main job as a suite: `rlnav suite results/main/suite.yaml` (README, "Set up and go").
# Supervised two-stage and direct-RGB on a small cost-labelled dataset (two seeds each), a short
# behaviour cloning run and a short PPO run on the frozen two-stage backbone, beside the
# reference policies, on the same test episodes of every built-in family.
name: main
threads: 1                # torch threads per run; two runs at once on 2 cores
references: [random, straight, route-follower, expert]
runs:
  - algo: supervised
    backbones: [two-stage, direct-rgb]
    seeds: [0, 1]
    set: {epochs: 6, stage1_epochs: 6, train_frames: 1500, val_frames: 300}
  - algo: bc
    backbones: [direct-rgb]
    seeds: [0]
    demos: {family: corridor, episodes: 40}
    set: {steps: 300, eval_freq: 150, eval_episodes: 5}
  - algo: ppo
    backbones: [two-stage]
    seeds: [0]
    init_from: supervised   # the suite's supervised two-stage run of the same seed
    set: {backbone_mode: frozen, total_timesteps: 4096, eval_freq: 2048, eval_episodes: 5,
          vec_env: dummy}
evaluate:
  families: [corridor, office, clutter, mixed]
  task: route
  split: test
  episodes: 25
  seed: 0
compare:
  - {name: two-stage vs direct-RGB (supervised), a: supervised two-stage,
     b: supervised direct-rgb}
  - {name: supervised vs behaviour cloning (direct-RGB), a: supervised direct-rgb,
     b: bc direct-rgb}
