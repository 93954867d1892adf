# The paper's offline comparison (its Table II) on rlnav's mixed worlds, as a suite: the four
# supervised variants (two-stage, two-stage-depth, direct-RGB, oracle), 3 seeds each, trained
# with policies/supervised.yaml on 4,000 mixed train frames (800 val) for 10 epochs (stage 1
# and stage 2 each, for the two-stage variants), then evaluated offline on 2,000 test frames
# (worlds no run trained in) beside the random baseline: offline/ holds the paper's table,
# each run's confusion matrix and example frames. The runs also fly 50 mixed test episodes.
#   rlnav suite results/paper/suite.yaml
name: paper
threads: 1
references: [random, straight, expert]
runs:
  - algo: supervised
    backbones: [two-stage, two-stage-depth, direct-rgb, oracle]
    seeds: [0, 1, 2]
    set: {family: mixed, train_frames: 4000, val_frames: 800, data_seed: 0, epochs: 10,
          stage1_epochs: 10}
offline: {family: mixed, frames: 2000, seed: 2}
evaluate:
  families: [mixed]
  task: route
  split: test
  episodes: 50
  seed: 0
compare:
  - {name: two-stage vs direct-RGB, a: supervised two-stage, b: supervised direct-rgb}
  - {name: two-stage vs its depth-only chain, a: supervised two-stage,
     b: supervised two-stage-depth}
