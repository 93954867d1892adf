# Issue 28, item 2: behaviour cloning (LeRobot) of the privileged expert from direct RGB against
# the number of demonstrations: 50, 200 and 800 expert episodes of corridor worlds, the
# optimiser steps growing with them (2 per episode: about two passes over the demos at every
# size; 200 episodes and 400 steps is the dagger suite's `0 rounds` run, the same unit), no
# DAgger, 2 seeds, flown on 200 route-task test episodes of corridor and mixed worlds.
#   rlnav suite results/demos/suite.yaml
#   python results/scaling/plot.py results/demos      # demos.png: success against demos
# 2,000 episodes (4,000 steps) is the next point: its demos took over 35 min to collect and merge
# beside the other units, its runs about 20 min each, longer than the sitting that ran this had
# left; add it back (episodes: 2000, steps: 4000, tag: 2000 episodes) and run again to add it.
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
evaluate:
  families: [corridor, mixed]
  task: route
  split: test
  episodes: 200
  seed: 0
compare:
  - {name: "BC, 800 vs 200 demos", a: "bc direct-rgb [800 episodes]", b: "bc direct-rgb [200 episodes]"}
  - {name: "BC, 200 vs 50 demos", a: "bc direct-rgb [200 episodes]", b: "bc direct-rgb [50 episodes]"}
