# The paper's salt-finger case (section 7) on a 2-core CPU, sized to finish in about two hours on one core:
# MADDPG on DDCMarl-v0 (128 x 512, 8 wall segments, maximise Nu) with its shipped config section but the
# feed-forward CnnPolicy, for 12 episodes (2,400 actions: the first 2 of random actions, then 10 learning).
# The paper's GRU actor does not fit: one thread here takes 6.5 minutes to simulate an episode and 4.9 s per
# GRU gradient step (0.46 s with CnnPolicy), so a learning episode costs 23 minutes with the GRU and 8 with
# CnnPolicy; the replay buffer (0.7 MB per flow step) is too large to carry a run over to a later sitting.
# Beside it the uncontrolled flow and the PD controller, evaluated from the shipped baseline state (u, T
# spun up, the salty-bottom layer inserted at t = 0). Results in benchmarks/results/study/ddc_cpu/.
study: ddc_cpu
checkpoint_every: 2
evaluation: {episode_length: 200}

runs:
  - {name: maddpg-cnn, algo: maddpg, env: sb3_convection/DDCMarl-v0, params: {policy: CnnPolicy}, seeds: [0],
     episodes: 12}
  - {name: zero, controller: zero, env: sb3_convection/DDC-v0}
  - {name: pd, controller: pd, env: sb3_convection/DDC-v0}
