# Issue 28, item 2: the supervised frames curve of results/scaling (1,500, 6,000 and 24,000
# cost-labelled mixed frames, direct RGB and the oracle) carried to 48,000 frames: the same
# recipe (6 epochs, 300 validation frames), direct RGB, two seeds, flown on the same first 100
# test episodes per family as results/scaling. A suite of its own because results/scaling's run
# folders were not kept (a suite flies only runs it has): its points and this one's are on the
# same episodes, but their difference is not paired here.
#   rlnav suite results/scaling-48k/suite.yaml
#   python results/scaling/plot.py results/scaling results/scaling-48k   # both suites' points
name: scaling-48k
threads: 1
references: [straight, route-follower, expert]
runs:
  - algo: supervised
    backbones: [direct-rgb]
    seeds: [0, 1]
    tag: 48000 frames
    set: {epochs: 6, stage1_epochs: 6, train_frames: 48000, val_frames: 300}
evaluate:
  families: [corridor, mixed]
  task: route
  split: test
  episodes: 100
  seed: 0
