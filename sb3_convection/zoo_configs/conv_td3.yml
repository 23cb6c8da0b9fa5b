# ConvTD3 (sb3_convection.conv_td3), the paper's single-agent configuration: Tables 1 and 2 of the
# paper, its TD3 defaults (policy_delay, target noise: Fujimoto et al. 2018) and its GRU windows. Keys
# marked "ours" are not in the paper. The policy is the recurrent "TD3 + GRU"; for "TD3, no GRU" pass
# -params policy:CnnPolicy policy_kwargs:None (sequence_length and burn_in are then unused).
# Floats in exponent notation need !!float (YAML 1.1 reads a bare 1e-3 as a string).

sb3_convection/RBC-v0:
  n_timesteps: 70000               # Table 1: 350 episodes x 200 actions
  policy: 'CnnGruPolicy'
  # Table 1: GRU hidden size 64. Critic (ours): the actor's encoder and GRU with their own weights,
  # then twin [256, 256] heads on the GRU state and the action
  policy_kwargs: "dict(hidden_size=64, net_arch=dict(pi=[], qf=[256, 256]))"
  n_envs: 8                        # ours: 8 environments in one solver batch (the paper ran one)
  learning_rate: !!float 1e-3      # Table 1: actor and critic
  batch_size: 64                   # Table 1
  tau: 0.005                       # Table 1
  gamma: 0.99                      # Table 1
  max_grad_norm: 0.75              # Table 1: gradient clip
  noise_type: 'decaying-normal'    # Table 1: sigma 0.1 -> 0.01 over the first 100 episodes
  noise_std: 0.1
  noise_std_final: 0.01
  noise_decay_episodes: 100
  zero_mean_coef: 2.0              # Table 2, TD3 column
  spatial_smoothness_coef: 0.02
  temporal_smoothness_coef: 0.025
  energy_coef: 0.1
  sequence_length: 16              # section 3.5: windows of L = 16 steps, the first 4 burn-in
  burn_in: 4
  policy_delay: 2                  # TD3 defaults (Fujimoto et al. 2018), which the paper follows
  target_policy_noise: 0.2
  target_noise_clip: 0.5
  buffer_size: 70000               # ours: the whole run
  learning_starts: 1000            # ours: 5 episodes of uniform random actions first
  train_freq: 1                    # ours, with gradient_steps: one update per transition, as with one env
  gradient_steps: -1

# 48x32 grid, 50 actions per episode: for tests and demos. The paper's values, with a shorter run,
# buffer and noise decay, and one update per 4 transitions
sb3_convection/RBCSmall-v0:
  n_timesteps: 5000                # 100 episodes
  policy: 'CnnGruPolicy'
  policy_kwargs: "dict(hidden_size=64, net_arch=dict(pi=[], qf=[256, 256]))"
  n_envs: 4
  learning_rate: !!float 1e-3
  batch_size: 64
  tau: 0.005
  gamma: 0.99
  max_grad_norm: 0.75
  noise_type: 'decaying-normal'
  noise_std: 0.1
  noise_std_final: 0.01
  noise_decay_episodes: 30
  zero_mean_coef: 2.0
  spatial_smoothness_coef: 0.02
  temporal_smoothness_coef: 0.025
  energy_coef: 0.1
  sequence_length: 16
  burn_in: 4
  policy_delay: 2
  target_policy_noise: 0.2
  target_noise_clip: 0.5
  buffer_size: 5000
  learning_starts: 200
  train_freq: 1
  gradient_steps: 1
