# Stock SB3 PPO on the same task, an on-policy baseline: an MLP on the flattened observation. The
# learning rate, epochs, GAE lambda, clip range and max_grad_norm are SB3's PPO defaults (those of rl-zoo3's
# continuous-control files); rollouts of one episode per environment and the network width are ours; the
# discount is the paper's, and the initial log std -2.3 (std 0.1) matches the paper's initial exploration noise.
# Floats in exponent notation need !!float.

sb3_convection/RBC-v0:
  n_timesteps: 70000             # 350 episodes x 200 actions
  policy: 'MlpPolicy'
  policy_kwargs: "dict(log_std_init=-2.3, net_arch=dict(pi=[256, 256], vf=[256, 256]))"
  n_envs: 8                      # one solver batch
  n_steps: 200                   # one episode per environment per rollout (1600 transitions)
  batch_size: 200
  n_epochs: 10
  learning_rate: !!float 3e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  max_grad_norm: 0.5

# 48x32 grid, 50 actions per episode: for tests and demos
sb3_convection/RBCSmall-v0:
  n_timesteps: 5000
  policy: 'MlpPolicy'
  policy_kwargs: "dict(log_std_init=-2.3, net_arch=dict(pi=[64, 64], vf=[64, 64]))"
  n_envs: 4
  n_steps: 50
  batch_size: 50
  n_epochs: 10
  learning_rate: !!float 3e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  max_grad_norm: 0.5
