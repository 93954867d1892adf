# Issue 28, items 2 and 3: behaviour cloning (LeRobot) of the privileged expert from direct RGB
# against the number of demonstrations: 50, 200, 800 and 2,000 expert episodes of corridor
# worlds, the optimiser steps growing with them (2 per episode: about two passes over the demos
# at every size; 200 episodes and 400 steps is the dagger suite's `0 rounds` run, the same unit),
# no DAgger; and the 800- and 2,000-demo runs followed by 10 DAgger rounds as the dagger suite
# ran them (30 episodes flown by the policy, labelled by the expert, 100 steps each). 2 seeds,
# flown on 200 route-task test episodes of corridor and mixed worlds.
# Each run is flown as it keeps it (its checkpoint best on 5 validation episodes); the DAgger
# runs and the 2,000-demo runs are flown at their last checkpoint too (`fly: last`, tags ending
# in "last": the same runs, not trained again), since with 5 validation episodes the best can
# come before the first DAgger round.
#   rlnav suite results/demos/suite.yaml
#   python results/scaling/plot.py results/demos      # demos.png: success against demos
name: demos
threads: 1
references: [straight, route-follower, expert]
runs:
  - algo: bc
    backbones: [direct-rgb]
    seeds: [0, 1]
    demos: {family: corridor, episodes: 50, seed: 0}
    tag: 50 episodes
    set: {steps: 100, eval_freq: 200, eval_episodes: 5, dagger_rounds: 0,
          dagger_episodes: 30, dagger_steps: 100}
  - algo: bc
    backbones: [direct-rgb]
    seeds: [0, 1]
    demos: {family: corridor, episodes: 200, seed: 0}
    tag: 200 episodes
    set: {steps: 400, eval_freq: 200, eval_episodes: 5, dagger_rounds: 0,
          dagger_episodes: 30, dagger_steps: 100}
  - algo: bc
    backbones: [direct-rgb]
    seeds: [0, 1]
    demos: {family: corridor, episodes: 800, seed: 0}
    tag: 800 episodes
    set: {steps: 1600, eval_freq: 200, eval_episodes: 5, dagger_rounds: 0,
          dagger_episodes: 30, dagger_steps: 100}
  - algo: bc
    backbones: [direct-rgb]
    seeds: [0, 1]
    demos: {family: corridor, episodes: 2000, seed: 0}
    tag: 2000 episodes
    set: {steps: 4000, eval_freq: 200, eval_episodes: 5, dagger_rounds: 0,
          dagger_episodes: 30, dagger_steps: 100}
  - algo: bc
    backbones: [direct-rgb]
    seeds: [0, 1]
    demos: {family: corridor, episodes: 800, seed: 0}
    tag: 800 episodes + 10 rounds
    set: {steps: 1600, eval_freq: 200, eval_episodes: 5, dagger_rounds: 10,
          dagger_episodes: 30, dagger_steps: 100}
  - algo: bc
    backbones: [direct-rgb]
    seeds: [0, 1]
    demos: {family: corridor, episodes: 2000, seed: 0}
    tag: 2000 episodes + 10 rounds
    set: {steps: 4000, eval_freq: 200, eval_episodes: 5, dagger_rounds: 10,
          dagger_episodes: 30, dagger_steps: 100}
  - algo: bc
    backbones: [direct-rgb]
    seeds: [0, 1]
    demos: {family: corridor, episodes: 2000, seed: 0}
    tag: 2000 episodes last
    fly: last
    set: {steps: 4000, eval_freq: 200, eval_episodes: 5, dagger_rounds: 0,
          dagger_episodes: 30, dagger_steps: 100}
  - algo: bc
    backbones: [direct-rgb]
    seeds: [0, 1]
    demos: {family: corridor, episodes: 800, seed: 0}
    tag: 800 episodes + 10 rounds last
    fly: last
    set: {steps: 1600, eval_freq: 200, eval_episodes: 5, dagger_rounds: 10,
          dagger_episodes: 30, dagger_steps: 100}
  - algo: bc
    backbones: [direct-rgb]
    seeds: [0, 1]
    demos: {family: corridor, episodes: 2000, seed: 0}
    tag: 2000 episodes + 10 rounds last
    fly: last
    set: {steps: 4000, eval_freq: 200, eval_episodes: 5, dagger_rounds: 10,
          dagger_episodes: 30, dagger_steps: 100}
evaluate:
  families: [corridor, mixed]
  task: route
  split: test
  episodes: 200
  seed: 0
compare:
  - {name: "BC, 2000 vs 800 demos", a: "bc direct-rgb [2000 episodes]", b: "bc direct-rgb [800 episodes]"}
  - {name: "BC, 800 vs 200 demos", a: "bc direct-rgb [800 episodes]", b: "bc direct-rgb [200 episodes]"}
  - {name: "BC, 200 vs 50 demos", a: "bc direct-rgb [200 episodes]", b: "bc direct-rgb [50 episodes]"}
  - {name: "800 demos, 10 DAgger rounds vs none", a: "bc+dagger direct-rgb [800 episodes + 10 rounds]",
     b: "bc direct-rgb [800 episodes]"}
  - {name: "2000 demos, 10 DAgger rounds vs none", a: "bc+dagger direct-rgb [2000 episodes + 10 rounds]",
     b: "bc direct-rgb [2000 episodes]"}
  - {name: "2000 demos + 10 DAgger rounds, last vs validation-best checkpoint",
     a: "bc+dagger direct-rgb [2000 episodes + 10 rounds last]",
     b: "bc+dagger direct-rgb [2000 episodes + 10 rounds]"}
  - {name: "2000 demos, last vs validation-best checkpoint", a: "bc direct-rgb [2000 episodes last]",
     b: "bc direct-rgb [2000 episodes]"}
  - {name: "2000 demos, 10 DAgger rounds vs none (both last)",
     a: "bc+dagger direct-rgb [2000 episodes + 10 rounds last]", b: "bc direct-rgb [2000 episodes last]"}
  - {name: "2000 demos + 10 DAgger rounds (last) vs 2000 demos (validation-best)",
     a: "bc+dagger direct-rgb [2000 episodes + 10 rounds last]", b: "bc direct-rgb [2000 episodes]"}
  - {name: "800 demos, 10 DAgger rounds vs none (last vs validation-best)",
     a: "bc+dagger direct-rgb [800 episodes + 10 rounds last]", b: "bc direct-rgb [800 episodes]"}
