# The paper's design (Table 3) on the paper's grid, for a GPU or a cluster: its six configurations x 3 seeds
# x 350 episodes, the stock SB3 baselines at the same environment-step budget, and the classical
# controllers. `python -m sb3_convection.study plan rbc_paper.yml` gives its cost on the machine at hand.
# Every run trains its algorithm's shipped config section (zoo_configs/<algo>.yml: the paper's Tables 1-2
# for conv_td3 and maddpg, the same shared values for the stock algorithms) with the overrides below.
study: rbc_paper
checkpoint_every: 10
evaluation: {episode_length: 200}     # the paper's episode, from the uncontrolled steady state
runs:
  # ConvTD3 (single agent, 10 segments)
  - {name: conv_td3-cnn, algo: conv_td3, env: sb3_convection/RBC-v0, params: {policy: CnnPolicy, policy_kwargs: null},
     seeds: [0, 1, 2], episodes: 350}
  - {name: conv_td3-gru, algo: conv_td3, env: sb3_convection/RBC-v0, seeds: [0, 1, 2], episodes: 350}
  # MADDPG (10 agents, local patches, centralised critic)
  - {name: maddpg-cnn, algo: maddpg, env: sb3_convection/RBCMarl-v0, seeds: [0, 1, 2], episodes: 350}
  - {name: maddpg-gru, algo: maddpg, env: sb3_convection/RBCMarl-v0, params: {policy: CnnGruPolicy}, seeds: [0, 1, 2], episodes: 350}
  - {name: maddpg-stack4, algo: maddpg, env: sb3_convection/RBCMarl-v0, params: {frame_stack: 4}, seeds: [0, 1, 2], episodes: 350}
  - {name: maddpg-wide, algo: maddpg, env: sb3_convection/RBCMarl-v0,
     params: {policy_kwargs: "dict(features_extractor_kwargs=dict(channels=(16, 48)))"}, seeds: [0, 1, 2], episodes: 350}
  # stock SB3 and sb3-contrib, with the package's convolutional trunk where they take one
  - {name: td3-cnn, algo: td3, env: sb3_convection/RBC-v0, seeds: [0, 1, 2], episodes: 350,
     params: {policy: CnnPolicy, policy_kwargs: "dict(features_extractor_class=FlowCnnExtractor, normalize_images=False, net_arch=[256, 256])"}}
  - {name: sac-cnn, algo: sac, env: sb3_convection/RBC-v0, seeds: [0, 1, 2], episodes: 350,
     params: {policy: CnnPolicy, policy_kwargs: "dict(features_extractor_class=FlowCnnExtractor, normalize_images=False, net_arch=[256, 256])"}}
  - {name: td3-mlp, algo: td3, env: sb3_convection/RBC-v0, seeds: [0, 1, 2], episodes: 350}
  - {name: ppo-cnn, algo: ppo, env: sb3_convection/RBC-v0, seeds: [0, 1, 2], episodes: 350,
     params: {policy: CnnPolicy, policy_kwargs: "dict(features_extractor_class=FlowCnnExtractor, normalize_images=False, log_std_init=-2.3, net_arch=dict(pi=[256], vf=[256]))"}}
  - {name: recurrent_ppo-cnn, algo: recurrent_ppo, env: sb3_convection/RBC-v0, seeds: [0, 1, 2], episodes: 350,
     params: {policy: CnnLstmPolicy, policy_kwargs: "dict(features_extractor_class=FlowCnnExtractor, normalize_images=False, log_std_init=-2.3, lstm_hidden_size=64, net_arch=dict(pi=[256], vf=[256]))"}}
  # classical controllers
  - {name: zero, controller: zero, env: sb3_convection/RBC-v0}
  - {name: pd, controller: pd, env: sb3_convection/RBC-v0}
