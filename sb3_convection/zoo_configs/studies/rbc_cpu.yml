# What a 2-core CPU completes (in trials of up to about two hours; results in benchmarks/results/study/rbc_cpu/):
# the paper's grid for the feed-forward configurations and the strongest stock baselines, and the small
# grid (48 x 32) for all six paper configurations and all stock baselines, 3 seeds each at equal
# environment-step budgets. Every run trains its algorithm's shipped config section with the overrides
# below. The small grid's episodes are lengthened to the paper's 200 actions (300 time units): its flows
# coalesce from 4 rolls to 2 as the paper's do, but only from t = 40-150 on, after the 50 actions of
# RBCSmall-v0's own episodes; its runs then take the paper's budget and noise schedule.
study: rbc_cpu
checkpoint_every: 10
evaluation: {episode_length: 200}

x-small-grid: &small_env {episode_length: 200}
# the paper grid's schedule on the small grid: noise 0.1 -> 0.01 over 100 episodes, one update per transition
x-small-single: &small_single {noise_decay_episodes: 100, learning_starts: 1000, buffer_size: 30000, gradient_steps: -1}
x-small-sac: &small_sac {learning_starts: 1000, buffer_size: 30000, gradient_steps: -1}  # SAC explores by its own entropy
x-small-marl: &small_marl {noise_decay_episodes: 100, learning_starts: 4000, buffer_size: 300000}
x-cnn-kwargs: &flow_cnn "dict(features_extractor_class=FlowCnnExtractor, normalize_images=False, net_arch=[256, 256])"

runs:
  # ---------------------------------------------------------------- paper grid, 96 x 64
  - {name: maddpg-cnn-paper, algo: maddpg, env: sb3_convection/RBCMarl-v0, seeds: [0, 1, 2], episodes: 150}
  - {name: conv_td3-cnn-paper, algo: conv_td3, env: sb3_convection/RBC-v0, params: {policy: CnnPolicy, policy_kwargs: null},
     seeds: [0, 1, 2], episodes: 150}
  - {name: maddpg-gru-paper, algo: maddpg, env: sb3_convection/RBCMarl-v0, params: {policy: CnnGruPolicy}, seeds: [0], episodes: 40}
  - {name: td3-cnn-paper, algo: td3, env: sb3_convection/RBC-v0, params: {policy: CnnPolicy, policy_kwargs: *flow_cnn},
     seeds: [0], episodes: 150}
  # three seeds: the one stock row whose first seed beat the paper's MADDPG here
  - {name: sac-cnn-paper, algo: sac, env: sb3_convection/RBC-v0, params: {policy: CnnPolicy, policy_kwargs: *flow_cnn},
     seeds: [0, 1, 2], episodes: 150}
  # the small grid's best MADDPG row and strongest stock row, on the paper's grid
  - {name: maddpg-nstep5-paper, algo: maddpg, env: sb3_convection/RBCMarl-v0, params: {n_steps: 5}, seeds: [0, 1, 2],
     episodes: 150}
  - {name: td3-mlp-paper, algo: td3, env: sb3_convection/RBC-v0, seeds: [0, 1, 2], episodes: 150}
  - {name: zero-paper, controller: zero, env: sb3_convection/RBC-v0}
  - {name: pd-paper, controller: pd, env: sb3_convection/RBC-v0}
  # ---------------------------------------------------------------- small grid, 48 x 32
  - {name: maddpg-cnn-small, algo: maddpg, env: sb3_convection/RBCMarlSmall-v0, env_kwargs: *small_env,
     params: *small_marl, seeds: [0, 1, 2], episodes: 150}
  # not the paper's: rewards ten times larger (m = 10 in its eq. 11), so the action losses weigh ten times less
  # against the critic (the lead of rbc_diagnostics' m10 run); offered to stock TD3 with the same change
  - {name: maddpg-m10-small, algo: maddpg, env: sb3_convection/RBCMarlSmall-v0, env_kwargs: {<<: *small_env, reward_scale: 10.0},
     params: *small_marl, seeds: [0, 1, 2], episodes: 150}
  # not the paper's: n-step critic targets (n = 5), so that the critic's values reach the horizon of gamma within
  # the budget (rbc_diagnostics' nstep5 run: its critic lags the returns by 25 % after 60 episodes, 75 % with n = 1)
  - {name: maddpg-nstep5-small, algo: maddpg, env: sb3_convection/RBCMarlSmall-v0, env_kwargs: *small_env,
     params: {<<: *small_marl, n_steps: 5}, seeds: [0, 1, 2], episodes: 150}
  # not the paper's: each episode starts from four rolls or from two (drawn per episode), so that the replay
  # buffer holds the two-roll flow's low Nu the actors must find (rbc_diagnostics' mixed-starts run);
  # evaluated from four rolls, as every other row
  - {name: maddpg-mixed-small, algo: maddpg, env: sb3_convection/RBCMarlSmall-v0,
     env_kwargs: {<<: *small_env, baseline: benchmarks/results/states/four_and_two_rolls_48x32.pt}, params: *small_marl,
     evaluation: {env_kwargs: {baseline: null}}, seeds: [0, 1, 2], episodes: 150}
  - {name: maddpg-nstep5-mixed-small, algo: maddpg, env: sb3_convection/RBCMarlSmall-v0,
     env_kwargs: {<<: *small_env, baseline: benchmarks/results/states/four_and_two_rolls_48x32.pt},
     params: {<<: *small_marl, n_steps: 5}, evaluation: {env_kwargs: {baseline: null}}, seeds: [0, 1, 2], episodes: 150}
  # 100 episodes, so that a trial fits two hours of a core (study plan here: 2.45 hours for 150); the paper's
  # recurrent MADDPG passes a rolling Nu_late of 1.9 at episode 49
  - {name: maddpg-gru-small, algo: maddpg, env: sb3_convection/RBCMarlSmall-v0, env_kwargs: *small_env,
     params: {<<: *small_marl, policy: CnnGruPolicy}, seeds: [0, 1, 2], episodes: 100}
  - {name: maddpg-stack4-small, algo: maddpg, env: sb3_convection/RBCMarlSmall-v0, env_kwargs: *small_env,
     params: {<<: *small_marl, frame_stack: 4}, seeds: [0, 1, 2], episodes: 150}
  - {name: maddpg-wide-small, algo: maddpg, env: sb3_convection/RBCMarlSmall-v0, env_kwargs: *small_env,
     params: {<<: *small_marl, policy_kwargs: "dict(features_extractor_kwargs=dict(channels=(16, 48)))"}, seeds: [0, 1, 2], episodes: 150}
  # Vignon et al.'s multi-agent formulation: every agent sees the whole field, rolled to centre its segment
  - {name: maddpg-recentred-small, algo: maddpg, env: sb3_convection/RBCMarlSmall-v0,
     env_kwargs: {<<: *small_env, observation: recentred}, params: *small_marl, seeds: [0, 1, 2], episodes: 150}
  - {name: conv_td3-cnn-small, algo: conv_td3, env: sb3_convection/RBCSmall-v0, env_kwargs: *small_env,
     params: {<<: *small_single, policy: CnnPolicy, policy_kwargs: null}, seeds: [0, 1, 2], episodes: 150}
  - {name: conv_td3-gru-small, algo: conv_td3, env: sb3_convection/RBCSmall-v0, env_kwargs: *small_env,
     params: *small_single, seeds: [0, 1, 2], episodes: 150}
  # not the paper's: one convolutional encoder for actor and critic, trained by the critic (SAC-AE, DrQ)
  - {name: conv_td3-gru-shared-small, algo: conv_td3, env: sb3_convection/RBCSmall-v0, env_kwargs: *small_env,
     params: {<<: *small_single, policy_kwargs: "dict(hidden_size=64, net_arch=dict(pi=[], qf=[256, 256]), share_features_extractor=True)"},
     seeds: [0, 1, 2], episodes: 150}
  - {name: td3-cnn-small, algo: td3, env: sb3_convection/RBCSmall-v0, env_kwargs: *small_env,
     params: {<<: *small_single, policy: CnnPolicy, policy_kwargs: *flow_cnn}, seeds: [0, 1, 2], episodes: 150}
  - {name: td3-cnn-m10-small, algo: td3, env: sb3_convection/RBCSmall-v0, env_kwargs: {<<: *small_env, reward_scale: 10.0},
     params: {<<: *small_single, policy: CnnPolicy, policy_kwargs: *flow_cnn}, seeds: [0, 1, 2], episodes: 150}
  - {name: sac-cnn-small, algo: sac, env: sb3_convection/RBCSmall-v0, env_kwargs: *small_env,
     params: {<<: *small_sac, policy: CnnPolicy, policy_kwargs: *flow_cnn}, seeds: [0, 1, 2], episodes: 150}
  - {name: td3-mlp-small, algo: td3, env: sb3_convection/RBCSmall-v0, env_kwargs: *small_env,
     params: *small_single, seeds: [0, 1, 2], episodes: 150}
  - {name: ppo-cnn-small, algo: ppo, env: sb3_convection/RBCSmall-v0, env_kwargs: *small_env, seeds: [0, 1, 2], episodes: 150,
     params: {policy: CnnPolicy, n_steps: 200, batch_size: 200,
              policy_kwargs: "dict(features_extractor_class=FlowCnnExtractor, normalize_images=False, log_std_init=-2.3, net_arch=dict(pi=[256], vf=[256]))"}}
  - {name: recurrent_ppo-cnn-small, algo: recurrent_ppo, env: sb3_convection/RBCSmall-v0, env_kwargs: *small_env, seeds: [0, 1, 2],
     episodes: 150, params: {policy: CnnLstmPolicy, n_steps: 200, batch_size: 400,
     policy_kwargs: "dict(features_extractor_class=FlowCnnExtractor, normalize_images=False, log_std_init=-2.3, lstm_hidden_size=64, net_arch=dict(pi=[256], vf=[256]))"}}
  - {name: zero-small, controller: zero, env: sb3_convection/RBCSmall-v0, env_kwargs: *small_env}
  - {name: pd-small, controller: pd, env: sb3_convection/RBCSmall-v0, env_kwargs: *small_env}
