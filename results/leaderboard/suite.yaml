# The leaderboard suite: the main job's policies on 200 test episodes per family, so that
# intervals are narrow enough to separate the learned policies. It trains nothing of its own:
# the main suite's runs are its runs (the same folders under runs/suites/).
#   rlnav suite results/leaderboard/suite.yaml
name: leaderboard
threads: 1
include: [../main/suite.yaml]
evaluate:
  families: [corridor, office, clutter, mixed]
  task: route
  split: test
  episodes: 200
  seed: 0
compare:
  - {name: two-stage vs direct-RGB (supervised), a: supervised two-stage,
     b: supervised direct-rgb}
  - {name: supervised vs behaviour cloning (direct-RGB), a: supervised direct-rgb,
     b: bc direct-rgb}
  - {name: PPO on the frozen two-stage backbone vs supervised two-stage, a: ppo two-stage/frozen,
     b: supervised two-stage}
