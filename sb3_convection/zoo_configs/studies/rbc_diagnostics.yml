# Diagnostics of MADDPG and ConvTD3 CnnPolicy on the small grid (48 x 32, the paper's 200-action episodes):
# each run changes one thing of the shipped section, to find why the paper's configuration does not keep the
# Nu it reaches in its first learning episodes, and (the conv_td3-* runs) why stock TD3 beats ConvTD3. Short
# budgets; runs stopped early are reported with the episodes they did (benchmarks/results/study/rbc_diagnostics/).
study: rbc_diagnostics
checkpoint_every: 10
evaluation: {episode_length: 200}

x-small-grid: &small_env {episode_length: 200}
x-decay-40: &decay40 {noise_decay_episodes: 40, learning_starts: 4000, buffer_size: 120000}
x-decay-100: &decay100 {noise_decay_episodes: 100, learning_starts: 4000, buffer_size: 300000}
# rbc_cpu.yml's single-agent schedule (its conv_td3-cnn-small row): noise 0.1 -> 0.01 over 100 episodes
x-small-single: &small_single {noise_decay_episodes: 100, learning_starts: 1000, buffer_size: 30000, gradient_steps: -1,
                               policy: CnnPolicy, policy_kwargs: null}
x-no-action-losses: &no_action_losses {zero_mean_coef: 0.0, spatial_smoothness_coef: 0.0, temporal_smoothness_coef: 0.0, energy_coef: 0.0}

runs:
  # the shipped section, with the noise decaying over 40 episodes
  - {name: paper-decay40, algo: maddpg, env: sb3_convection/RBCMarlSmall-v0, env_kwargs: *small_env, params: *decay40,
     seeds: [0], episodes: 60}
  # gradient clipping off
  - {name: noclip-decay40, algo: maddpg, env: sb3_convection/RBCMarlSmall-v0, env_kwargs: *small_env,
     params: {<<: *decay40, max_grad_norm: 100.0}, seeds: [0], episodes: 60}
  # the four auxiliary action losses off
  - {name: noaux-decay40, algo: maddpg, env: sb3_convection/RBCMarlSmall-v0, env_kwargs: *small_env,
     params: {<<: [*decay40, *no_action_losses]}, seeds: [0], episodes: 60}
  # faster target networks: a Bellman backup per 50 updates instead of 200
  - {name: tau0.02, algo: maddpg, env: sb3_convection/RBCMarlSmall-v0, env_kwargs: *small_env,
     params: {<<: *decay100, tau: 0.02}, seeds: [0], episodes: 50}
  # no previous-action channel in the observation
  - {name: noprev, algo: maddpg, env: sb3_convection/RBCMarlSmall-v0, env_kwargs: {<<: *small_env, previous_action_channel: false},
     params: *decay100, seeds: [0], episodes: 50}
  # rewards ten times larger (m = 10 in eq. 11): the action losses weigh ten times less against the critic
  - {name: m10, algo: maddpg, env: sb3_convection/RBCMarlSmall-v0, env_kwargs: {<<: *small_env, reward_scale: 10.0},
     params: *decay100, seeds: [0, 1], episodes: 50}
  # every episode from the stable two-roll state (python benchmarks/coalescence.py --nx 48 --ny 32 --save-state
  # benchmarks/results/states/two_rolls_48x32.pt; run the study from the repository's root): can the learner
  # hold two rolls below what zero actuation gives there (2.095), the mechanism behind the paper's 1.83?
  - {name: two-rolls, algo: maddpg, env: sb3_convection/RBCMarlSmall-v0,
     env_kwargs: {<<: *small_env, baseline: benchmarks/results/states/two_rolls_48x32.pt}, params: *decay100, seeds: [0, 1], episodes: 60}
  # episodes start from four rolls or from two, drawn at random (python benchmarks/coalescence.py --nx 48 --ny 32
  # --save-starts benchmarks/results/states/four_and_two_rolls_48x32.pt), evaluated from four rolls as every
  # other run: does what is learnt on two rolls carry over to a route from four?
  - {name: mixed-starts, algo: maddpg, env: sb3_convection/RBCMarlSmall-v0,
     env_kwargs: {<<: *small_env, baseline: benchmarks/results/states/four_and_two_rolls_48x32.pt}, params: *decay100,
     evaluation: {env_kwargs: {baseline: null}}, seeds: [0, 1], episodes: 60}
  - {name: zero-two-rolls, controller: zero, env: sb3_convection/RBCSmall-v0,
     env_kwargs: {<<: *small_env, baseline: benchmarks/results/states/two_rolls_48x32.pt}}
  - {name: pd-two-rolls, controller: pd, env: sb3_convection/RBCSmall-v0,
     env_kwargs: {<<: *small_env, baseline: benchmarks/results/states/two_rolls_48x32.pt}}
  # n-step returns (n = 5, not the paper's): the critics lag the returns by 75 % after 60 episodes and by 45 %
  # after 150, about one Bellman backup per target-network time (400 updates), so they see a shorter horizon
  # than gamma = 0.99 gives; five steps per backup reach it within the budget. With gamma = 0.995 as well, a
  # 30-action coalescence breaks even below Nu 2.03 instead of 1.94 (benchmarks/coalescence.py --gamma 0.995)
  - {name: nstep5, algo: maddpg, env: sb3_convection/RBCMarlSmall-v0, env_kwargs: *small_env,
     params: {<<: *decay100, n_steps: 5}, seeds: [0, 1], episodes: 60}
  - {name: nstep5-g995, algo: maddpg, env: sb3_convection/RBCMarlSmall-v0, env_kwargs: *small_env,
     params: {<<: *decay100, n_steps: 5, gamma: 0.995}, seeds: [0, 1], episodes: 60}
  # a loss on the actor's values before its tanh (preactivation_coef, not the paper's): with n-step targets the
  # actors saturate (74-78 % of the outputs beyond +-0.99 in maddpg-nstep5-small) and one seed in three ends on
  # an open-loop profile, where every gradient through the tanh vanishes; the loss's gradient 2 z does not
  - {name: nstep5-preact, algo: maddpg, env: sb3_convection/RBCMarlSmall-v0, env_kwargs: *small_env,
     params: {<<: *decay100, n_steps: 5, preactivation_coef: 0.05}, seeds: [0, 1], episodes: 60}
  # two updates per transition instead of one: the critics lag the returns by about one Bellman backup per
  # target-network time, which more updates per flow step shorten in episodes (in updates, 60 episodes here
  # are 120 of the paper's configuration)
  - {name: utd2, algo: maddpg, env: sb3_convection/RBCMarlSmall-v0, env_kwargs: *small_env,
     params: {<<: *decay100, gradient_steps: 2}, seeds: [0, 1, 2], episodes: 60}
  # three times the exploration noise (0.3 decaying to 0.01 over 100 episodes): the rolls merge after a large
  # perturbation, which the paper's 0.1 rarely gives, and the one stock row that leads on the paper's grid (SAC)
  # explores by its entropy instead
  - {name: noise0.3, algo: maddpg, env: sb3_convection/RBCMarlSmall-v0, env_kwargs: *small_env,
     params: {<<: *decay100, noise_std: 0.3}, seeds: [0, 1, 2], episodes: 60}
  # episodes start anywhere along the forced route from four rolls to two, drawn at random (python
  # benchmarks/coalescence.py --nx 48 --ny 32 --save-route benchmarks/results/states/coalescence_route_48x32.pt:
  # the four-roll state, the states after 10, 20, ..., 60 actions of one wavelength at the cap, whose rolls count
  # 4, 4, 4, 4, 2, 2, and the final two-roll state), evaluated from four rolls: mixed-starts taught the learner to
  # hold two rolls but not the way there; here it meets every stage of that way
  - {name: route-starts, algo: maddpg, env: sb3_convection/RBCMarlSmall-v0,
     env_kwargs: {<<: *small_env, baseline: benchmarks/results/states/coalescence_route_48x32.pt}, params: *decay100,
     evaluation: {env_kwargs: {baseline: null}}, seeds: [0, 1, 2], episodes: 60}
  # ConvTD3 (rbc_cpu's conv_td3-cnn-small: 2.306, 2.350, 2.507) against stock TD3 with the same trunk (2.202 x 3):
  # the two differ by the auxiliary action losses and the gradient clipping; each is taken away in turn
  - {name: conv_td3-noaux, algo: conv_td3, env: sb3_convection/RBCSmall-v0, env_kwargs: *small_env,
     params: {<<: [*small_single, *no_action_losses]}, seeds: [0, 1], episodes: 150}
  - {name: conv_td3-noclip, algo: conv_td3, env: sb3_convection/RBCSmall-v0, env_kwargs: *small_env,
     params: {<<: *small_single, max_grad_norm: 100.0}, seeds: [0, 1], episodes: 150}
  - {name: zero, controller: zero, env: sb3_convection/RBCSmall-v0, env_kwargs: *small_env}
  - {name: pd, controller: pd, env: sb3_convection/RBCSmall-v0, env_kwargs: *small_env}
