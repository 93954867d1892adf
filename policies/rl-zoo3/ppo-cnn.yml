# rl-baselines3-zoo hyperparameters for rlnav's envs with SB3's CnnPolicy on the RGB image.
# The same PPO settings as policies/ppo.yaml. Train and evaluate (README, "rl-baselines3-zoo"):
#   python -m rl_zoo3.train --algo ppo --env rlnav/Corridor-v0 --gym-packages rlnav \
#     --conf-file policies/rl-zoo3/ppo-cnn.yml --eval-freq 10000 --eval-episodes 10 \
#     --n-eval-envs 1 --vec-env subproc -n 100000
# Set torch to one thread beside the subprocess workers on 2 cores: OMP_NUM_THREADS=1.
rlnav/Corridor-v0: &defaults
  policy: 'CnnPolicy'
  n_envs: 4
  n_timesteps: !!float 1e5
  n_steps: 256
  batch_size: 256
  n_epochs: 4
  learning_rate: !!float 3e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.01
  vf_coef: 0.5
  max_grad_norm: 0.5
  # each episode's success in rl-zoo3's monitor files (for plot_train -y success)
  monitor_kwargs: "dict(info_keywords=('is_success',))"
rlnav/Office-v0: *defaults
rlnav/Clutter-v0: *defaults
rlnav/Mixed-v0: *defaults
rlnav/Building-v0: *defaults
