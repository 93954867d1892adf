# Recipe for the toy `a2c` algo (tests/toy_algos/a2c): stable-baselines3's A2C, tiny budget.
family: corridor
image_size: [32, 40]
num_worlds: 4
total_timesteps: 40
n_steps: 8
learning_rate: 0.0007
features_dim: 16
