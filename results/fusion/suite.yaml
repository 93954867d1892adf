# Multi-frame fusion as a suite: for supervised, BC and PPO, `none` against stack, late and gru
# over K=3 frames, on the direct-RGB backbone, 3 seeds each, trained and tested on corridor
# worlds (route task, 200 test episodes).
#   rlnav suite results/fusion/suite.yaml --dry-run    # the plan and its time estimate
#   rlnav suite results/fusion/suite.yaml              # resumable: run again to go on
# Design: per seed, a supervised `none` run trained from scratch on windows of K frames (it reads
# the newest; tag `perception`) is the perception every other run of that seed starts from,
# frozen: the supervised heads (`none` again, the like-for-like control, and the fused ones) and
# every BC and PPO run. So the four fusions see the same per-frame features and differ in the
# history they are given alone. PPO also runs `recurrent: lstm` (sb3-contrib's RecurrentPPO: an
# LSTM state over the episode, one frame a step).
# Direct-RGB only: the same grid on the two-stage backbone too (add `two-stage` to every
# `backbones`) is about 6 hours on 2 cores, longer than one sitting on a machine that keeps its
# work folder; docs/fusion-results.md says what it would take.
name: fusion
threads: 1
references: [straight, route-follower, expert]
runs:
  - algo: supervised
    backbones: [direct-rgb]
    seeds: [0, 1, 2]
    tag: perception
    set: {family: corridor, frames: 3, fusion: none, epochs: 6, stage1_epochs: 6,
          train_frames: 1500, val_frames: 300}
  - algo: supervised
    backbones: [direct-rgb]
    seeds: [0, 1, 2]
    init_from: supervised [perception]
    set: {family: corridor, frames: 3, fusion: none, backbone_mode: frozen, epochs: 6,
          train_frames: 1500, val_frames: 300}
  - algo: supervised
    backbones: [direct-rgb]
    seeds: [0, 1, 2]
    init_from: supervised [perception]
    set: {family: corridor, frames: 3, fusion: stack, backbone_mode: frozen, epochs: 6,
          train_frames: 1500, val_frames: 300}
  - algo: supervised
    backbones: [direct-rgb]
    seeds: [0, 1, 2]
    init_from: supervised [perception]
    set: {family: corridor, frames: 3, fusion: late, backbone_mode: frozen, epochs: 6,
          train_frames: 1500, val_frames: 300}
  - algo: supervised
    backbones: [direct-rgb]
    seeds: [0, 1, 2]
    init_from: supervised [perception]
    set: {family: corridor, frames: 3, fusion: gru, backbone_mode: frozen, epochs: 6,
          train_frames: 1500, val_frames: 300}
  - algo: bc
    backbones: [direct-rgb]
    seeds: [0, 1, 2]
    demos: {family: corridor, episodes: 200, seed: 0}
    init_from: supervised [perception]
    set: {frames: 3, fusion: none, backbone_mode: frozen, steps: 1500, eval_freq: 500}
  - algo: bc
    backbones: [direct-rgb]
    seeds: [0, 1, 2]
    demos: {family: corridor, episodes: 200, seed: 0}
    init_from: supervised [perception]
    set: {frames: 3, fusion: stack, backbone_mode: frozen, steps: 1500, eval_freq: 500}
  - algo: bc
    backbones: [direct-rgb]
    seeds: [0, 1, 2]
    demos: {family: corridor, episodes: 200, seed: 0}
    init_from: supervised [perception]
    set: {frames: 3, fusion: late, backbone_mode: frozen, steps: 1500, eval_freq: 500}
  - algo: bc
    backbones: [direct-rgb]
    seeds: [0, 1, 2]
    demos: {family: corridor, episodes: 200, seed: 0}
    init_from: supervised [perception]
    set: {frames: 3, fusion: gru, backbone_mode: frozen, steps: 1500, eval_freq: 500}
  - algo: ppo
    backbones: [direct-rgb]
    seeds: [0, 1, 2]
    init_from: supervised [perception]
    set: {family: corridor, frames: 3, fusion: none, backbone_mode: frozen, total_timesteps: 15000,
          eval_freq: 5000, vec_env: dummy}
  - algo: ppo
    backbones: [direct-rgb]
    seeds: [0, 1, 2]
    init_from: supervised [perception]
    set: {family: corridor, frames: 3, fusion: stack, backbone_mode: frozen, total_timesteps: 15000,
          eval_freq: 5000, vec_env: dummy}
  - algo: ppo
    backbones: [direct-rgb]
    seeds: [0, 1, 2]
    init_from: supervised [perception]
    set: {family: corridor, frames: 3, fusion: late, backbone_mode: frozen, total_timesteps: 15000,
          eval_freq: 5000, vec_env: dummy}
  - algo: ppo
    backbones: [direct-rgb]
    seeds: [0, 1, 2]
    init_from: supervised [perception]
    set: {family: corridor, frames: 3, fusion: gru, backbone_mode: frozen, total_timesteps: 15000,
          eval_freq: 5000, vec_env: dummy}
  - algo: ppo    # RecurrentPPO: the slot run.sh gave PPO's gru before PPO had the window GRU
    backbones: [direct-rgb]
    seeds: [0, 1, 2]
    init_from: supervised [perception]
    set: {family: corridor, recurrent: lstm, backbone_mode: frozen, total_timesteps: 15000,
          eval_freq: 5000, vec_env: dummy}
offline:    # the offline table of every supervised run: 600 labelled corridor test frames
  family: corridor
  frames: 600
  seed: 2
evaluate:
  families: [corridor]
  task: route
  split: test
  episodes: 200
  seed: 0
compare:  # each fusion against none on the same frozen features (paired, same episodes)
  - {name: supervised direct-rgb stack vs none, a: "supervised direct-rgb/frozen +stack/3", b: "supervised direct-rgb/frozen +none/3"}
  - {name: supervised direct-rgb late vs none, a: "supervised direct-rgb/frozen +late/3", b: "supervised direct-rgb/frozen +none/3"}
  - {name: supervised direct-rgb gru vs none, a: "supervised direct-rgb/frozen +gru/3", b: "supervised direct-rgb/frozen +none/3"}
  - {name: bc direct-rgb stack vs none, a: "bc direct-rgb/frozen +stack/3", b: "bc direct-rgb/frozen +none/3"}
  - {name: bc direct-rgb late vs none, a: "bc direct-rgb/frozen +late/3", b: "bc direct-rgb/frozen +none/3"}
  - {name: bc direct-rgb gru vs none, a: "bc direct-rgb/frozen +gru/3", b: "bc direct-rgb/frozen +none/3"}
  - {name: ppo direct-rgb stack vs none, a: "ppo direct-rgb/frozen +stack/3", b: "ppo direct-rgb/frozen +none/3"}
  - {name: ppo direct-rgb late vs none, a: "ppo direct-rgb/frozen +late/3", b: "ppo direct-rgb/frozen +none/3"}
  - {name: ppo direct-rgb gru vs none, a: "ppo direct-rgb/frozen +gru/3", b: "ppo direct-rgb/frozen +none/3"}
  - {name: ppo direct-rgb lstm vs none, a: "ppo direct-rgb/frozen +lstm", b: "ppo direct-rgb/frozen +none/3"}
