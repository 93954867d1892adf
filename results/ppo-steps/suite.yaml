# Issue 28, item 2: PPO against env steps on frozen features, where PPO's cost is the env's:
# the privileged-map backbone's features (the results/privileged suite's supervised runs: the
# static obstacles' clearance map and the goal, 1,500 cost-labelled mixed frames, 6 epochs),
# frozen, a new policy and value head learned by PPO (policies/ppo.yaml: corridor train worlds,
# route task) for 4,096 (results/privileged's run, the same unit), 16,000, 128,000 and
# 1,000,000 env steps, 2 seeds, one process per run (vec_env dummy), flown on results/privileged's
# 200 test episodes per family. The camera backbones' frozen features cost a network's forward
# pass a step (frozen two-stage 125 env steps/s in `rlnav bench learn`), so 1M steps of them
# would take over 2 hours a run on these 2 cores.
#   rlnav suite results/ppo-steps/suite.yaml
#   python results/scaling/plot.py results/ppo-steps    # ppo-steps.png: success against steps
name: ppo-steps
threads: 1
references: [straight, route-follower, expert]
runs:
  - algo: supervised
    backbones: [privileged-map]
    seeds: [0, 1]
    set: {epochs: 6, train_frames: 1500, val_frames: 300}
  - algo: ppo
    backbones: [privileged-map]
    seeds: [0, 1]
    init_from: supervised
    tag: 4096 steps
    set: {backbone_mode: frozen, total_timesteps: 4096, eval_freq: 2048, eval_episodes: 5,
          vec_env: dummy}
  - algo: ppo
    backbones: [privileged-map]
    seeds: [0, 1]
    init_from: supervised
    tag: 16000 steps
    set: {backbone_mode: frozen, total_timesteps: 16000, eval_freq: 4000, eval_episodes: 5,
          vec_env: dummy}
  - algo: ppo
    backbones: [privileged-map]
    seeds: [0, 1]
    init_from: supervised
    tag: 128000 steps
    set: {backbone_mode: frozen, total_timesteps: 128000, eval_freq: 16000, eval_episodes: 5,
          vec_env: dummy}
  - algo: ppo
    backbones: [privileged-map]
    seeds: [0, 1]
    init_from: supervised
    tag: 1000000 steps
    set: {backbone_mode: frozen, total_timesteps: 1000000, eval_freq: 50000, eval_episodes: 5,
          vec_env: dummy}
evaluate:
  families: [corridor, mixed]
  task: route
  split: test
  episodes: 200
  seed: 0
compare:
  - {name: "PPO on the frozen map features, 1M vs 128k steps", a: "ppo privileged-map/frozen [1000000 steps]",
     b: "ppo privileged-map/frozen [128000 steps]"}
  - {name: "PPO on the frozen map features, 128k vs 16k steps", a: "ppo privileged-map/frozen [128000 steps]",
     b: "ppo privileged-map/frozen [16000 steps]"}
  - {name: "PPO on the frozen map features, 16k vs 4k steps", a: "ppo privileged-map/frozen [16000 steps]",
     b: "ppo privileged-map/frozen [4096 steps]"}
  - {name: "PPO at 1M steps vs the supervised run its features come from",
     a: "ppo privileged-map/frozen [1000000 steps]", b: supervised privileged-map}
