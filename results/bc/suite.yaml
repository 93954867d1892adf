# Behaviour cloning of the privileged expert with LeRobot (policies/bc.yaml: the rlnav_bc policy,
# route task with the goal observation) on 200 expert demonstrations per family, trained on
# corridor or on mixed demos (the tag), two backbones, 3 seeds, without and with 3 DAgger rounds
# (30 episodes flown by the policy and labelled by the expert each), on the same 100 test
# episodes per family as results/ppo/:
# - two-stage frozen: the features of the supervised two-stage run of the same seed (the main
#   job's recipe), 1,500 steps, DAgger rounds of 300 steps;
# - direct-RGB from scratch: 400 steps, DAgger rounds of 100 steps.
#   rlnav suite results/bc/suite.yaml
# Run from a fresh clone on 2 cores in 2 h 23 min with CI beside it (training 1 h 11 min, then
# 6,200 episodes); the dry run had estimated 1 h 26 min.
name: bc
threads: 1
references: [random, straight, route-follower, expert]
runs:
  - algo: supervised
    backbones: [two-stage]
    seeds: [0, 1, 2]
    set: {epochs: 6, stage1_epochs: 6, train_frames: 1500, val_frames: 300}
  - algo: bc
    backbones: [two-stage]
    seeds: [0, 1, 2]
    demos: {family: corridor, episodes: 200, seed: 0}
    init_from: supervised
    tag: corridor
    set: {backbone_mode: frozen, steps: 1500, eval_freq: 500, dagger_rounds: 0,
          dagger_episodes: 30, dagger_steps: 300}
  - algo: bc
    backbones: [direct-rgb]
    seeds: [0, 1, 2]
    demos: {family: corridor, episodes: 200, seed: 0}
    tag: corridor
    set: {steps: 400, eval_freq: 200, eval_episodes: 5, dagger_rounds: 0,
          dagger_episodes: 30, dagger_steps: 100}
  - algo: bc
    backbones: [two-stage]
    seeds: [0, 1, 2]
    demos: {family: corridor, episodes: 200, seed: 0}
    init_from: supervised
    tag: corridor dagger
    set: {backbone_mode: frozen, steps: 1500, eval_freq: 500, dagger_rounds: 3,
          dagger_episodes: 30, dagger_steps: 300}
  - algo: bc
    backbones: [direct-rgb]
    seeds: [0, 1, 2]
    demos: {family: corridor, episodes: 200, seed: 0}
    tag: corridor dagger
    set: {steps: 400, eval_freq: 200, eval_episodes: 5, dagger_rounds: 3,
          dagger_episodes: 30, dagger_steps: 100}
  - algo: bc
    backbones: [two-stage]
    seeds: [0, 1, 2]
    demos: {family: mixed, episodes: 200, seed: 0}
    init_from: supervised
    tag: mixed
    set: {backbone_mode: frozen, steps: 1500, eval_freq: 500, dagger_rounds: 0,
          dagger_episodes: 30, dagger_steps: 300}
  - algo: bc
    backbones: [direct-rgb]
    seeds: [0, 1, 2]
    demos: {family: mixed, episodes: 200, seed: 0}
    tag: mixed
    set: {steps: 400, eval_freq: 200, eval_episodes: 5, dagger_rounds: 0,
          dagger_episodes: 30, dagger_steps: 100}
  - algo: bc
    backbones: [two-stage]
    seeds: [0, 1, 2]
    demos: {family: mixed, episodes: 200, seed: 0}
    init_from: supervised
    tag: mixed dagger
    set: {backbone_mode: frozen, steps: 1500, eval_freq: 500, dagger_rounds: 3,
          dagger_episodes: 30, dagger_steps: 300}
  - algo: bc
    backbones: [direct-rgb]
    seeds: [0, 1, 2]
    demos: {family: mixed, episodes: 200, seed: 0}
    tag: mixed dagger
    set: {steps: 400, eval_freq: 200, eval_episodes: 5, dagger_rounds: 3,
          dagger_episodes: 30, dagger_steps: 100}
evaluate:
  families: [corridor, mixed]
  task: route
  split: test
  episodes: 100
  seed: 0
compare:
  - {name: "DAgger vs plain BC (direct-RGB, corridor demos)",
     a: "bc+dagger direct-rgb [corridor dagger]", b: "bc direct-rgb [corridor]"}
  - {name: "DAgger vs plain BC (direct-RGB, mixed demos)",
     a: "bc+dagger direct-rgb [mixed dagger]", b: "bc direct-rgb [mixed]"}
  - {name: "DAgger vs plain BC (frozen two-stage, corridor demos)",
     a: "bc+dagger two-stage/frozen [corridor dagger]", b: "bc two-stage/frozen [corridor]"}
  - {name: "DAgger vs plain BC (frozen two-stage, mixed demos)",
     a: "bc+dagger two-stage/frozen [mixed dagger]", b: "bc two-stage/frozen [mixed]"}
  - {name: "frozen two-stage vs direct-RGB for BC+DAgger (mixed demos)",
     a: "bc+dagger two-stage/frozen [mixed dagger]", b: "bc+dagger direct-rgb [mixed dagger]"}
  - {name: "frozen two-stage vs direct-RGB for BC+DAgger (corridor demos)",
     a: "bc+dagger two-stage/frozen [corridor dagger]", b: "bc+dagger direct-rgb [corridor dagger]"}
  - {name: "BC on frozen two-stage (corridor demos) vs the supervised two-stage it starts from",
     a: "bc two-stage/frozen [corridor]", b: supervised two-stage}
  - {name: "BC+DAgger on frozen two-stage, mixed vs corridor demos",
     a: "bc+dagger two-stage/frozen [mixed dagger]", b: "bc+dagger two-stage/frozen [corridor dagger]"}
