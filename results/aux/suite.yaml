# Issue 28, item 3: depth and normals as auxiliary targets of an end-to-end network. The
# `direct-rgb-aux` backbone is direct RGB whose supervised training also predicts depth and
# normals from its third convolution (stage 1's losses against the true ones, weighted 1;
# Mirowski et al. 2017's auxiliary depth); it decides from the same layers as direct RGB. Both
# train with the main job's supervised recipe (cost-labelled mixed frames, 6 epochs), two
# seeds, at 1,500 frames (so the direct-RGB runs are the main job's own: the same folders and
# weights) and at 6,000, flown on the leaderboard's first 200 test episodes of corridor and
# mixed.
#   rlnav suite results/aux/suite.yaml
name: aux
threads: 1
references: [straight, expert]
runs:
  - algo: supervised
    backbones: [direct-rgb, direct-rgb-aux]
    seeds: [0, 1]
    set: {epochs: 6, stage1_epochs: 6, train_frames: 1500, val_frames: 300}
  - algo: supervised
    backbones: [direct-rgb, direct-rgb-aux]
    seeds: [0, 1]
    tag: 6000 frames
    set: {epochs: 6, stage1_epochs: 6, train_frames: 6000, val_frames: 300}
evaluate:
  families: [corridor, mixed]
  task: route
  split: test
  episodes: 200
  seed: 0
compare:
  - {name: auxiliary depth and normals vs none (supervised direct RGB),
     a: supervised direct-rgb-aux, b: supervised direct-rgb}
  - {name: "auxiliary depth and normals vs none (supervised direct RGB, 6000 frames)",
     a: "supervised direct-rgb-aux [6000 frames]", b: "supervised direct-rgb [6000 frames]"}
