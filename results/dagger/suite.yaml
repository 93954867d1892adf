# Issue 28, items 2 and 3: BC + DAgger (LeRobot) from direct RGB against the number of DAgger
# rounds. The recipe is the bc suite's best camera-only policy (results/bc: direct RGB from
# scratch on 200 corridor expert demos, 400 steps, then rounds of 30 episodes flown by the
# policy, labelled by the expert, 100 steps each), with 0, 3 and 10 rounds, 3 seeds (2 for 10
# rounds: its third seed was left out of the run for time, a 10-round unit took 50 min beside
# another suite; add 2 back and run again to train only it), flown on the first 100 of the
# ceilings suite's 200 test episodes per family (the episodes of results/scaling; the second
# 100 were left for time: set `episodes: 200` and run again to fly only those).
#   rlnav suite results/dagger/suite.yaml
#   python results/scaling/plot.py results/dagger     # dagger.png: success against rounds
name: dagger
threads: 1
references: [straight, route-follower, expert]
runs:
  - algo: bc
    backbones: [direct-rgb]
    seeds: [0, 1, 2]
    demos: {family: corridor, episodes: 200, seed: 0}
    tag: 0 rounds
    set: {steps: 400, eval_freq: 200, eval_episodes: 5, dagger_rounds: 0,
          dagger_episodes: 30, dagger_steps: 100}
  - algo: bc
    backbones: [direct-rgb]
    seeds: [0, 1, 2]
    demos: {family: corridor, episodes: 200, seed: 0}
    tag: 3 rounds
    set: {steps: 400, eval_freq: 200, eval_episodes: 5, dagger_rounds: 3,
          dagger_episodes: 30, dagger_steps: 100}
  - algo: bc
    backbones: [direct-rgb]
    seeds: [0, 1]
    demos: {family: corridor, episodes: 200, seed: 0}
    tag: 10 rounds
    set: {steps: 400, eval_freq: 200, eval_episodes: 5, dagger_rounds: 10,
          dagger_episodes: 30, dagger_steps: 100}
evaluate:
  families: [corridor, mixed]
  task: route
  split: test
  episodes: 100
  seed: 0
compare:
  - {name: "DAgger, 10 vs 3 rounds", a: "bc+dagger direct-rgb [10 rounds]",
     b: "bc+dagger direct-rgb [3 rounds]"}
  - {name: "DAgger, 3 vs 0 rounds", a: "bc+dagger direct-rgb [3 rounds]",
     b: "bc direct-rgb [0 rounds]"}
  - {name: "DAgger, 10 vs 0 rounds", a: "bc+dagger direct-rgb [10 rounds]",
     b: "bc direct-rgb [0 rounds]"}
