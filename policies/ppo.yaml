# Recipe for `rlnav train --algo ppo` (stable-baselines3 PPO; keys: rlnav/algos/ppo/,
# PPOConfig; SB3's names where SB3 has one). Override any key with --set KEY=VALUE.
family: corridor          # world family (or a family YAML file)
task: route               # route: reach the route's end; roam: fly max_steps without a crash
goal: true                # the goal observation (distance, bearing of the route 2 m ahead)
image_size: [64, 80]
num_worlds: 0             # 0: every train world; N: a fixed pool of N (generalisation studies)
max_steps: 0              # 0: the env's default (3 x route length / 0.5 m + 10; roam: 60)
n_envs: 4                 # SubprocVecEnv workers (they use no torch)
vec_env: subproc          # subproc or dummy (in-process)
total_timesteps: 100000
learning_rate: 0.0003
n_steps: 256              # per env and rollout: 4 x 256 = 1024 steps per update
batch_size: 256
n_epochs: 4
gamma: 0.99
gae_lambda: 0.95
clip_range: 0.2
ent_coef: 0.01
vf_coef: 0.5
max_grad_norm: 0.5
features_dim: 256         # backbone features (must match init_from's)
policy_kwargs:            # SB3's policy_kwargs: net_arch, activation_fn (tanh, relu), ortho_init
  net_arch: {pi: [64], vf: [64]}
backbone_mode: scratch    # scratch | finetune | frozen (the last two need init_from)
init_from: ""             # a finished supervised run whose backbone PPO starts from
eval_freq: 10000          # env steps between closed-loop validation evaluations
eval_episodes: 10
frames: 1                 # observations per decision K (frame_history windows)
fusion: none              # none | stack | late | gru: how the window's K frames are joined
recurrent: none           # none | lstm: sb3-contrib's RecurrentPPO, an LSTM state over the
                          # episode, one frame a step (frames 1, fusion none)
threads: 1                # torch threads in the learner: 1 beside 4 workers on 2 cores
reproducible: true        # CPU-independent kernels (rlnav.core.torch_setup); --fast turns it off
