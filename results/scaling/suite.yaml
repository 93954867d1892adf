# Issue 28, item 2 (a first slice): supervised success against labelled frames. The main job's
# supervised recipe (cost-labelled mixed train frames, 6 epochs, 300 validation frames) at
# 1,500, 6,000 and 24,000 frames, for direct RGB and for the oracle (true depth and normals into
# the paper's stage 2: what the frames buy when seeing is perfect), two seeds each, flown on the
# first 100 of the ceilings suite's 200 test episodes per family (the 1,500-frame runs are
# results/ceilings' own, tagged). The run flew 100: the second 100 were left for time (the
# flights ran at about 90 episodes a minute with another suite beside); set `episodes: 200` and
# run again to fly only those. Two-stage is left out here: its stage 1 at 24,000 frames
# would take over an hour of the 2 cores. The oracle at 24,000 frames was left out of the run
# for time (its 6,000-frame units took 17 min each beside another suite; 24,000 would have taken
# over an hour more): add `oracle` to the last row's backbones and run the suite again, and only
# its units and their episodes are new.
#   rlnav suite results/scaling/suite.yaml
#   python results/scaling/plot.py results/scaling     # scaling.png from leaderboard.json
name: scaling
threads: 1
references: [straight, route-follower, expert]
runs:
  - algo: supervised
    backbones: [direct-rgb, oracle]
    seeds: [0, 1]
    tag: 1500 frames
    set: {epochs: 6, stage1_epochs: 6, train_frames: 1500, val_frames: 300}
  - algo: supervised
    backbones: [direct-rgb, oracle]
    seeds: [0, 1]
    tag: 6000 frames
    set: {epochs: 6, stage1_epochs: 6, train_frames: 6000, val_frames: 300}
  - algo: supervised
    backbones: [direct-rgb]
    seeds: [0, 1]
    tag: 24000 frames
    set: {epochs: 6, stage1_epochs: 6, train_frames: 24000, val_frames: 300}
evaluate:
  families: [corridor, mixed]
  task: route
  split: test
  episodes: 100
  seed: 0
compare:
  - {name: "direct RGB, 24000 vs 1500 frames", a: "supervised direct-rgb [24000 frames]",
     b: "supervised direct-rgb [1500 frames]"}
  - {name: "direct RGB, 6000 vs 1500 frames", a: "supervised direct-rgb [6000 frames]",
     b: "supervised direct-rgb [1500 frames]"}
  - {name: "direct RGB, 24000 vs 6000 frames", a: "supervised direct-rgb [24000 frames]",
     b: "supervised direct-rgb [6000 frames]"}
  - {name: "oracle, 6000 vs 1500 frames", a: "supervised oracle [6000 frames]",
     b: "supervised oracle [1500 frames]"}
  - {name: oracle vs direct RGB at 6000 frames, a: "supervised oracle [6000 frames]",
     b: "supervised direct-rgb [6000 frames]"}
