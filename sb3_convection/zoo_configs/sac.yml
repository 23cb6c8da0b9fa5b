# Stock SB3 SAC on the same task: an MLP on the flattened observation, automatic entropy tuning (so no
# action noise). Learning rate, tau, batch size and discount as in the paper's Table 1; keys marked
# "ours" are not in the paper. Floats in exponent notation need !!float.

sb3_convection/RBC-v0:
  n_timesteps: 70000             # 350 episodes x 200 actions
  policy: 'MlpPolicy'
  policy_kwargs: "dict(net_arch=[256, 256])"  # ours
  n_envs: 8                      # ours: 8 environments in one solver batch
  learning_rate: !!float 1e-3
  batch_size: 64
  tau: 0.005
  gamma: 0.99
  buffer_size: 70000             # ours: the whole run
  learning_starts: 1000          # ours
  train_freq: 1                  # ours: one update per transition
  gradient_steps: -1
  ent_coef: 'auto'

# 48x32 grid, 50 actions per episode: for tests and demos
sb3_convection/RBCSmall-v0:
  n_timesteps: 5000
  policy: 'MlpPolicy'
  policy_kwargs: "dict(net_arch=[64, 64])"
  n_envs: 4
  learning_rate: !!float 1e-3
  batch_size: 64
  tau: 0.005
  gamma: 0.99
  buffer_size: 5000
  learning_starts: 200
  train_freq: 1
  gradient_steps: 1
  ent_coef: 'auto'
