# Stock SB3 TD3, the baseline for ConvTD3 on the same task: an MLP on the flattened observation, no
# auxiliary action losses, no gradient clipping. The shared values are the paper's (Table 1): learning
# rate, tau, batch size, discount and the exploration noise. Keys marked "ours" are not in the paper.
# Floats in exponent notation need !!float (YAML 1.1 reads a bare 1e-3 as a string).

sb3_convection/RBC-v0:
  n_timesteps: 70000             # 350 episodes x 200 actions
  policy: 'MlpPolicy'
  policy_kwargs: "dict(net_arch=[256, 256])"  # ours: actor and critics on the 4x32x48 = 6144 inputs
  n_envs: 8                      # ours: 8 environments in one solver batch
  learning_rate: !!float 1e-3
  batch_size: 64
  tau: 0.005
  gamma: 0.99
  buffer_size: 70000             # ours: the whole run
  learning_starts: 1000          # ours: 5 episodes of uniform random actions first
  train_freq: 1                  # ours, with gradient_steps: one update per transition, as with one env
  gradient_steps: -1
  noise_type: 'decaying-normal'  # 0.1 -> 0.01 over the first 100 episodes
  noise_std: 0.1
  noise_std_final: 0.01
  noise_decay_episodes: 100

# 48x32 grid, 50 actions per episode: for tests and demos, minutes on a CPU
sb3_convection/RBCSmall-v0:
  n_timesteps: 5000              # 100 episodes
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
  noise_type: 'decaying-normal'
  noise_std: 0.1
  noise_std_final: 0.01
  noise_decay_episodes: 30

# The double-diffusive task of the paper's section 7 (8 wall segments, Nu maximised) for one agent that sees the
# whole cavity, so that it can hold a pattern tied to the wall's positions, as stock TD3's fixed profiles on
# RBC-v0. One flow: at 128 x 512 a batch of flows costs as much per flow as one (benchmarks/results/ddc_speed.md).
sb3_convection/DDC-v0:
  n_timesteps: 7200              # ours: 36 episodes x 200 actions, as DDCMarl-v0's
  policy: 'MlpPolicy'
  policy_kwargs: "dict(net_arch=[256, 256])"  # ours: actor and critics on the 5x128x32 = 20480 inputs
  n_envs: 1
  learning_rate: !!float 1e-3
  batch_size: 64
  tau: 0.005
  gamma: 0.99
  buffer_size: 7200              # ours: the whole run (about 1.2 GB)
  learning_starts: 400           # ours: 2 episodes of uniform random actions, as DDCMarl-v0's
  train_freq: 1
  gradient_steps: 1
  noise_type: 'decaying-normal'  # Table 1's schedule, as on RBC-v0
  noise_std: 0.1
  noise_std_final: 0.01
  noise_decay_episodes: 100

# 32x128 grid, 50 actions per episode: for tests and demos
sb3_convection/DDCSmall-v0:
  n_timesteps: 5000              # 100 episodes
  policy: 'MlpPolicy'
  policy_kwargs: "dict(net_arch=[64, 64])"
  n_envs: 1
  learning_rate: !!float 1e-3
  batch_size: 64
  tau: 0.005
  gamma: 0.99
  buffer_size: 5000
  learning_starts: 200
  train_freq: 1
  gradient_steps: 1
  noise_type: 'decaying-normal'
  noise_std: 0.1
  noise_std_final: 0.01
  noise_decay_episodes: 30
