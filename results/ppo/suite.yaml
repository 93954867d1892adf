# PPO (stable-baselines3, policies/ppo.yaml: route task with the goal observation) on three
# backbones, trained on corridor or on mixed train worlds, 3 seeds each, beside the supervised
# runs the frozen backbones come from and the reference policies, on the same 100 test episodes
# per family (corridor, mixed):
# - frozen two-stage and frozen direct-RGB: the features of the supervised run of the same
#   backbone and seed (the main job's recipe: 1,500 cost-labelled mixed frames, 6 epochs), a
#   new policy and value head on top, 30,000 env steps;
# - direct-RGB from scratch: 8,192 env steps (its updates cost about 200 times the frozen
#   head's).
# The tag says which family a run trained on. One process per run (vec_env dummy): two runs at
# once on 2 cores, one torch thread each.
#   rlnav suite results/ppo/suite.yaml
name: ppo
threads: 1
references: [random, straight, route-follower, expert]
runs:
  - algo: supervised
    backbones: [two-stage, direct-rgb]
    seeds: [0, 1, 2]
    set: {epochs: 6, stage1_epochs: 6, train_frames: 1500, val_frames: 300}
  - algo: ppo
    backbones: [two-stage, direct-rgb]
    seeds: [0, 1, 2]
    init_from: supervised
    tag: corridor
    set: {family: corridor, backbone_mode: frozen, total_timesteps: 30000, eval_freq: 5000,
          vec_env: dummy}
  - algo: ppo
    backbones: [two-stage, direct-rgb]
    seeds: [0, 1, 2]
    init_from: supervised
    tag: mixed
    set: {family: mixed, backbone_mode: frozen, total_timesteps: 30000, eval_freq: 5000,
          vec_env: dummy}
  - algo: ppo
    backbones: [direct-rgb]
    seeds: [0, 1, 2]
    tag: corridor
    set: {family: corridor, total_timesteps: 8192, eval_freq: 2048, vec_env: dummy}
  - algo: ppo
    backbones: [direct-rgb]
    seeds: [0, 1, 2]
    tag: mixed
    set: {family: mixed, total_timesteps: 8192, eval_freq: 2048, vec_env: dummy}
evaluate:
  families: [corridor, mixed]
  task: route
  split: test
  episodes: 100
  seed: 0
compare:
  - {name: PPO on frozen two-stage vs the supervised two-stage it starts from (corridor-trained),
     a: "ppo two-stage/frozen [corridor]", b: supervised two-stage}
  - {name: PPO on frozen direct-RGB vs the supervised direct-RGB it starts from (corridor-trained),
     a: "ppo direct-rgb/frozen [corridor]", b: supervised direct-rgb}
  - {name: frozen direct-RGB vs frozen two-stage features for PPO (corridor-trained),
     a: "ppo direct-rgb/frozen [corridor]", b: "ppo two-stage/frozen [corridor]"}
  - {name: PPO on frozen direct-RGB features vs direct-RGB from scratch (corridor-trained),
     a: "ppo direct-rgb/frozen [corridor]", b: "ppo direct-rgb [corridor]"}
  - {name: PPO on frozen direct-RGB trained on mixed vs on corridor,
     a: "ppo direct-rgb/frozen [mixed]", b: "ppo direct-rgb/frozen [corridor]"}
