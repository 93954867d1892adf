# The privileged-state ceiling (issue 28, item 1): the `privileged-map` backbone reads the env's
# `map` observation (the static obstacles' clearance around the robot: the expert's distance
# field, cut where the robot stands) and the goal, what the expert plans from, learned by each
# algo with the ceilings suite's recipes and budgets: supervised on 1,500 cost-labelled mixed
# frames collected with the map (6 epochs, two seeds; and, tagged goal, reading the goal with
# the route term in its labels, goal_weight 1, as results/route's goal runs), BC on 40 corridor
# expert demonstrations recorded with the map, PPO on the frozen features of the untagged
# supervised run. Flown on the ceilings suite's protocol in corridor and mixed worlds (the same
# 200 test episodes per family), beside the expert and the route follower, so that its rows
# stand beside results/ceilings' oracle and camera rows.
#   rlnav suite results/privileged/suite.yaml
name: privileged
threads: 1
references: [straight, route-follower, expert]
runs:
  - algo: supervised
    backbones: [privileged-map]
    seeds: [0, 1]
    set: {epochs: 6, train_frames: 1500, val_frames: 300}
  - algo: supervised
    backbones: [privileged-map]
    seeds: [0, 1]
    tag: goal
    set: {epochs: 6, train_frames: 1500, val_frames: 300, goal: true, goal_weight: 1.0}
  - algo: bc
    backbones: [privileged-map]
    seeds: [0]
    demos: {family: corridor, episodes: 40, images: [rgb, map]}
    set: {steps: 300, eval_freq: 150, eval_episodes: 5}
  - algo: ppo
    backbones: [privileged-map]
    seeds: [0]
    init_from: supervised
    set: {backbone_mode: frozen, total_timesteps: 4096, eval_freq: 2048, eval_episodes: 5,
          vec_env: dummy}
evaluate:
  families: [corridor, mixed]
  task: route
  split: test
  episodes: 200
  seed: 0
compare:
  - {name: expert vs supervised privileged-map, a: expert, b: supervised privileged-map}
  - {name: the goal term for supervised on the map, a: "supervised+goal privileged-map [goal]",
     b: supervised privileged-map}
  - {name: BC vs supervised on the map, a: bc privileged-map, b: supervised privileged-map}
  - {name: PPO on the frozen map features vs the supervised run they come from,
     a: ppo privileged-map/frozen, b: supervised privileged-map}
