# Ceilings (issue 28, item 1, in part): what perfect perception buys each algo. The `oracle`
# backbone reads the true depth and normals into the paper's stage 2; it is trained here with
# the main job's recipes and budgets for supervised, BC and PPO, and flown beside the main
# job's camera policies (two-stage, direct-RGB) and the references on the leaderboard's
# episodes (200 test episodes per family), so that every camera policy's shortfall splits into
# seeing (oracle - camera) and deciding (expert - oracle).
#   rlnav suite results/ceilings/suite.yaml
name: ceilings
threads: 1
include: [../main/suite.yaml]
runs:
  - algo: supervised
    backbones: [oracle]
    seeds: [0, 1]
    set: {epochs: 6, stage1_epochs: 6, train_frames: 1500, val_frames: 300}
  - algo: bc
    backbones: [oracle]
    seeds: [0]
    demos: {family: corridor, episodes: 40, images: [rgb, depth, normal]}
    set: {steps: 300, eval_freq: 150, eval_episodes: 5}
  - algo: ppo
    backbones: [oracle]
    seeds: [0]
    init_from: supervised   # the suite's supervised oracle run of the same seed
    set: {backbone_mode: frozen, total_timesteps: 4096, eval_freq: 2048, eval_episodes: 5,
          vec_env: dummy}
evaluate:
  families: [corridor, office, clutter, mixed]
  task: route
  split: test
  episodes: 200
  seed: 0
compare:
  - {name: oracle vs two-stage (supervised), a: supervised oracle, b: supervised two-stage}
  - {name: oracle vs direct-RGB (supervised), a: supervised oracle, b: supervised direct-rgb}
  - {name: oracle vs direct-RGB (BC), a: bc oracle, b: bc direct-rgb}
  - {name: oracle vs two-stage (PPO on the frozen backbone), a: ppo oracle/frozen,
     b: ppo two-stage/frozen}
  - {name: expert vs supervised oracle, a: expert, b: supervised oracle}
