# The route task's leaderboard: every algo on the same 200 test episodes per family (corridor,
# mixed), route task. It includes the PPO and BC suites (their runs, and their episodes where
# their stores hold them) and adds the supervised policies that read the goal: the main job's
# recipe and data with goal=true, the label adding the cost label's goal term (goal_weight 1
# for both backbones, 10 for direct-RGB).
#   rlnav suite results/route/suite.yaml
# From nothing it trains the PPO and BC suites' runs too: about 2 h of units and 3 h 10 min of
# closed loop on 2 cores (2026-12-24, two sittings; resumable: run it again to go on).
name: route
threads: 1
include: [../ppo/suite.yaml, ../bc/suite.yaml]
runs:
  - algo: supervised
    backbones: [two-stage, direct-rgb]
    seeds: [0, 1, 2]
    tag: goal
    set: {epochs: 6, stage1_epochs: 6, train_frames: 1500, val_frames: 300, goal: true,
          goal_weight: 1.0}
  - algo: supervised
    backbones: [direct-rgb]
    seeds: [0, 1, 2]
    tag: goal10
    set: {epochs: 6, stage1_epochs: 6, train_frames: 1500, val_frames: 300, goal: true,
          goal_weight: 10.0}
evaluate:
  families: [corridor, mixed]
  task: route
  split: test
  episodes: 200
  seed: 0
compare:
  - {name: two-stage vs direct-RGB (supervised), a: supervised two-stage,
     b: supervised direct-rgb}
  - {name: reading the goal (supervised direct-RGB), a: "supervised+goal direct-rgb [goal]",
     b: supervised direct-rgb}
  - {name: a heavier goal term (supervised direct-RGB), a: "supervised+goal direct-rgb [goal10]",
     b: "supervised+goal direct-rgb [goal]"}
  - {name: BC+DAgger vs supervised (direct-RGB; mixed demos),
     a: "bc+dagger direct-rgb [mixed dagger]",
     b: supervised direct-rgb}
  - {name: PPO on frozen direct-RGB vs supervised direct-RGB (corridor-trained),
     a: "ppo direct-rgb/frozen [corridor]", b: supervised direct-rgb}
