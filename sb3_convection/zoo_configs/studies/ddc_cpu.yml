# The paper's salt-finger case (section 7) on a 2-core CPU, sized to finish in about two hours on one core:
# MADDPG on DDCMarl-v0 (128 x 512, 8 wall segments, maximise Nu) with its shipped config section but the
# feed-forward CnnPolicy, three seeds of 8 episodes each (1,600 actions: the first 2 of random actions, then 6
# learning), with and without a pre-activation loss and without the energy loss, one trial per core: about
# eighteen hours of one core in all.
# The paper's GRU actor does not fit: a gradient step takes 4.9 s with it against 0.46 s with CnnPolicy
# (one thread, the other core busy), and the replay buffer (0.7 MB per flow step) is too large to keep beside
# the committed results, so a trial must finish on the machine that starts it. With a trial on each core a
# learning episode took 12.5 minutes here (its 200 actions of simulation and 200 updates), so 8 episodes are
# what about two hours allow.
# Beside it the uncontrolled flow and the PD controller, evaluated from the shipped baseline state (u, T
# spun up, the salty-bottom layer inserted at t = 0). Results in benchmarks/results/study/ddc_cpu/.
study: ddc_cpu
checkpoint_every: 2
# no critic check: its rollout of three more episodes would cost another 40 minutes here
evaluation: {episode_length: 200, value_check: false}

runs:
  - {name: maddpg-cnn, algo: maddpg, env: sb3_convection/DDCMarl-v0, params: {policy: CnnPolicy}, seeds: [0, 1, 2],
     episodes: 8}
  # maddpg-cnn's seed 2 saturated its actor at -1 on every segment, which the zero mean turns into no actuation;
  # the loss on the actor's values before its tanh (not the paper's) keeps it off the saturation
  - {name: maddpg-cnn-preact, algo: maddpg, env: sb3_convection/DDCMarl-v0,
     params: {policy: CnnPolicy, preactivation_coef: 0.05}, seeds: [0, 1, 2], episodes: 8}
  # the evaluations' Nu rose with their actions' amplitude (applied a_rms 0.33 and 0.40 gave the two highest, 12.46
  # and 12.47 over the episode) while the energy loss pulls the actions to zero: the same without it (the loss before
  # the tanh stays, against saturation)
  - {name: maddpg-cnn-preact-noenergy, algo: maddpg, env: sb3_convection/DDCMarl-v0,
     params: {policy: CnnPolicy, preactivation_coef: 0.05, energy_coef: 0.0}, seeds: [0, 1, 2], episodes: 8}
  # the MADDPG actor sees only its patch of a periodic flow, with no position, while a fixed one-wavelength pattern
  # at the cap raises Nu by 27 % (benchmarks/results/ddc_forcing.md): stock TD3, one agent on the whole cavity, can
  # tie a pattern to the wall. Its updates are cheap (an MLP), so a trial is its simulation: 1.4 hours here alone,
  # 1.7-1.9 beside another trial
  - {name: td3-mlp, algo: td3, env: sb3_convection/DDC-v0, seeds: [0, 1, 2], episodes: 8}
  - {name: zero, controller: zero, env: sb3_convection/DDC-v0}
  - {name: pd, controller: pd, env: sb3_convection/DDC-v0}
