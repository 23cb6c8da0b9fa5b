# The paper's salt-finger case (section 7) on a 2-core CPU: MADDPG with the GRU actor on DDCMarl-v0 (128 x 512,
# 8 wall segments, maximise Nu), its shipped config section, for 16 episodes (3,200 actions: the first 2 of
# random actions, then 14 learning), about what six hours of one core allow (on a loaded machine an episode
# took 19 minutes of simulation, and a learning one 37 minutes with its 200 updates); beside it the
# uncontrolled flow and the PD controller, evaluated from the shipped baseline state (u, T spun up, the
# salty-bottom layer inserted at t = 0). Results in benchmarks/results/study/ddc_cpu/; the trial checkpoints
# every 2 episodes, so it can be finished over several sittings with `study run ddc_cpu.yml --output ...
# --resume` (the checkpoint, replay buffer included, stays on the machine: it is not committed).
study: ddc_cpu
checkpoint_every: 2
evaluation: {episode_length: 200}

runs:
  - {name: maddpg-gru, algo: maddpg, env: sb3_convection/DDCMarl-v0, seeds: [0], episodes: 16}
  - {name: zero, controller: zero, env: sb3_convection/DDC-v0}
  - {name: pd, controller: pd, env: sb3_convection/DDC-v0}
