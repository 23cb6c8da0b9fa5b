# MADDPG (sb3_convection.maddpg), the paper's multi-agent configurations: Tables 1 and 2 of the paper
# (MADDPG columns), its TD3 devices and its GRU windows. Keys marked "ours" are not in the paper.
# The sections are this trainer's multi-agent ids, the native multi-agent VecEnv (make_marl_vec_env)
# with one row per agent: n_envs flows of 10 agents are 10 n_envs rows, and n_timesteps, buffer_size
# and learning_starts count rows (agent transitions), as SB3 counts environments. rl-zoo3's own
# trainer (--zoo) cannot build this VecEnv.
#
# A section is "MADDPG, no GRU"; the paper's other three configurations are one override each
# (actor parameters on RBCMarl-v0's 4 x 32 x 15 patches; tests/test_cli.py builds every line below):
#   no GRU   (54,609): the section as it is
#   GRU      (79,569): -params policy:CnnGruPolicy
#   stack 4  (56,337): -params frame_stack:4
#   wide     (81,537): -params policy_kwargs:"dict(features_extractor_kwargs=dict(channels=(16, 48)))"
# Floats in exponent notation need !!float (YAML 1.1 reads a bare 1e-3 as a string).

sb3_convection/RBCMarl-v0:
  n_timesteps: 700000              # Table 1: 350 episodes x 200 actions x 10 agent rows
  policy: 'CnnPolicy'
  n_envs: 1                        # the paper's one flow (10 rows); more flows give fewer updates per transition
  learning_rate: !!float 1e-3      # Table 1: actor and critic
  batch_size: 32                   # Table 1: blocks (the 10 agents of one flow at one step)
  tau: 0.005                       # Table 1
  gamma: 0.99                      # Table 1
  max_grad_norm: 0.75              # Table 1: gradient clip
  noise_type: 'decaying-normal'    # Table 1: sigma 0.1 -> 0.01 over the first 100 episodes of the flow
  noise_std: 0.1
  noise_std_final: 0.01
  noise_decay_episodes: 100
  zero_mean_coef: 0.1              # Table 2, MADDPG column
  spatial_smoothness_coef: 0.05
  temporal_smoothness_coef: 0.025
  energy_coef: 0.1
  sequence_length: 16              # section 3.5, for the GRU variant: windows of 16 steps, the first 4 burn-in
  burn_in: 4
  policy_delay: 2                  # TD3's devices, with the paper's values (Fujimoto et al. 2018)
  target_policy_noise: 0.2
  target_noise_clip: 0.5
  buffer_size: 300000              # ours: 30,000 flow steps of ~203 KB (about 6 GB)
  learning_starts: 4000            # ours: 2 episodes of uniform random actions (the GRU needs >= 16 x 10 rows)
  train_freq: 1                    # ours, with gradient_steps: one update per flow step
  gradient_steps: 1

# 48x32 grid, 50 actions per episode: for tests and demos. The paper's values, with a shorter run,
# buffer and noise decay
sb3_convection/RBCMarlSmall-v0:
  n_timesteps: 50000               # 100 episodes x 50 actions x 10 agent rows
  policy: 'CnnPolicy'
  n_envs: 1
  learning_rate: !!float 1e-3
  batch_size: 32
  tau: 0.005
  gamma: 0.99
  max_grad_norm: 0.75
  noise_type: 'decaying-normal'
  noise_std: 0.1
  noise_std_final: 0.01
  noise_decay_episodes: 30
  zero_mean_coef: 0.1
  spatial_smoothness_coef: 0.05
  temporal_smoothness_coef: 0.025
  energy_coef: 0.1
  sequence_length: 16
  burn_in: 4
  policy_delay: 2
  target_policy_noise: 0.2
  target_noise_clip: 0.5
  buffer_size: 50000               # the whole run
  learning_starts: 2000            # 4 episodes
  train_freq: 1
  gradient_steps: 1

# The double-diffusive task of the paper's section 7 (8 agents, Nu maximised): "the same MADDPG framework with
# GRU-augmented actors", so the paper's values above with CnnGruPolicy. The budget is ours: 36 episodes. On one
# CPU thread an episode takes 6.5 minutes of simulation and, once learning, 16 more of updates (4.9 s per
# gradient step): 36 episodes are most of a day there, a GPU run's budget (zoo_configs/studies/ddc_cpu.yml
# trains CnnPolicy, 0.46 s per gradient step, for 8 episodes on a CPU)
sb3_convection/DDCMarl-v0:
  n_timesteps: 57600               # ours: 36 episodes x 200 actions x 8 agent rows
  policy: 'CnnGruPolicy'           # section 7
  n_envs: 1
  learning_rate: !!float 1e-3
  batch_size: 32
  tau: 0.005
  gamma: 0.99
  max_grad_norm: 0.75
  noise_type: 'decaying-normal'
  noise_std: 0.1
  noise_std_final: 0.01
  noise_decay_episodes: 100        # Table 1's schedule: a 36-episode run ends at sigma 0.07
  zero_mean_coef: 0.1
  spatial_smoothness_coef: 0.05
  temporal_smoothness_coef: 0.025
  energy_coef: 0.1
  sequence_length: 16
  burn_in: 4
  policy_delay: 2
  target_policy_noise: 0.2
  target_noise_clip: 0.5
  buffer_size: 57600               # ours: the whole run, 7,200 flow steps of ~0.7 MB (about 5 GB)
  learning_starts: 3200            # ours: 2 episodes of uniform random actions
  train_freq: 1
  gradient_steps: 1

# 32x128 grid, 50 actions per episode: for tests and demos (the feed-forward actor, as RBCMarlSmall-v0's)
sb3_convection/DDCMarlSmall-v0:
  n_timesteps: 40000               # 100 episodes x 50 actions x 8 agent rows
  policy: 'CnnPolicy'
  n_envs: 1
  learning_rate: !!float 1e-3
  batch_size: 32
  tau: 0.005
  gamma: 0.99
  max_grad_norm: 0.75
  noise_type: 'decaying-normal'
  noise_std: 0.1
  noise_std_final: 0.01
  noise_decay_episodes: 30
  zero_mean_coef: 0.1
  spatial_smoothness_coef: 0.05
  temporal_smoothness_coef: 0.025
  energy_coef: 0.1
  sequence_length: 16
  burn_in: 4
  policy_delay: 2
  target_policy_noise: 0.2
  target_noise_clip: 0.5
  buffer_size: 40000               # the whole run
  learning_starts: 1600            # 4 episodes
  train_freq: 1
  gradient_steps: 1
