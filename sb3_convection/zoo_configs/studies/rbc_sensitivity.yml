# The paper's appendix sensitivity sweeps (Tables A1 and B1) on the small grid with MADDPG CnnPolicy, one
# seed each (three for N = 5): lambda_smooth 0.005 / 0.05 / 0.5, lambda_temporal 0.0025 / 0.025 / 0.25
# (the middle values are the shipped defaults, the "base" run) and N = 5 / 10 / 20 wall segments (agents).
# The paper ran them on its recurrent multi-agent configuration at 96 x 64; the small grid's episodes are
# lengthened to its 200 actions, as in rbc_cpu.yml.
study: rbc_sensitivity
checkpoint_every: 10
evaluation: {episode_length: 200}

x-small-grid: &small_env {episode_length: 200}
x-small-marl: &small_marl {noise_decay_episodes: 100, learning_starts: 4000, buffer_size: 300000}

runs:
  - {name: base, algo: maddpg, env: sb3_convection/RBCMarlSmall-v0, env_kwargs: *small_env, params: *small_marl,
     seeds: [0], episodes: 150}
  - {name: smooth-0.005, algo: maddpg, env: sb3_convection/RBCMarlSmall-v0, env_kwargs: *small_env,
     params: {<<: *small_marl, spatial_smoothness_coef: 0.005}, seeds: [0], episodes: 150}
  - {name: smooth-0.5, algo: maddpg, env: sb3_convection/RBCMarlSmall-v0, env_kwargs: *small_env,
     params: {<<: *small_marl, spatial_smoothness_coef: 0.5}, seeds: [0], episodes: 150}
  - {name: temporal-0.0025, algo: maddpg, env: sb3_convection/RBCMarlSmall-v0, env_kwargs: *small_env,
     params: {<<: *small_marl, temporal_smoothness_coef: 0.0025}, seeds: [0], episodes: 150}
  - {name: temporal-0.25, algo: maddpg, env: sb3_convection/RBCMarlSmall-v0, env_kwargs: *small_env,
     params: {<<: *small_marl, temporal_smoothness_coef: 0.25}, seeds: [0], episodes: 150}
  # three seeds: its first seed's evaluation merged the four rolls, which no ten-segment MADDPG run has done
  - {name: segments-5, algo: maddpg, env: sb3_convection/RBCMarlSmall-v0, env_kwargs: {<<: *small_env, n_segments: 5},
     params: {<<: *small_marl, learning_starts: 2000, buffer_size: 150000}, seeds: [0, 1, 2], episodes: 150}
  - {name: segments-20, algo: maddpg, env: sb3_convection/RBCMarlSmall-v0, env_kwargs: {<<: *small_env, n_segments: 20},
     params: {<<: *small_marl, learning_starts: 8000, buffer_size: 600000}, seeds: [0], episodes: 150}
  - {name: zero, controller: zero, env: sb3_convection/RBCSmall-v0, env_kwargs: *small_env}
  - {name: pd, controller: pd, env: sb3_convection/RBCSmall-v0, env_kwargs: *small_env}
