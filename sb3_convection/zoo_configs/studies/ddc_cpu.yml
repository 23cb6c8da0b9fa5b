# The paper's salt-finger case (section 7) on a 2-core CPU: MADDPG with the GRU actor on DDCMarl-v0 (128 x 512,
# 8 wall segments, maximise Nu), its shipped config section, for the 36 episodes (7,200 actions, about six
# hours on one core) that section budgets; beside it the uncontrolled flow and the PD controller, evaluated
# from the shipped baseline state (u, T spun up, the salty-bottom layer inserted at t = 0). Results in
# benchmarks/results/study/ddc_cpu/; the trial checkpoints every 2 episodes (about 25 minutes), so it can be
# finished over several sittings with `study run ddc_cpu.yml --output ... --resume`.
study: ddc_cpu
checkpoint_every: 2
evaluation: {episode_length: 200}

runs:
  - {name: maddpg-gru, algo: maddpg, env: sb3_convection/DDCMarl-v0, seeds: [0], episodes: 36}
  - {name: zero, controller: zero, env: sb3_convection/DDC-v0}
  - {name: pd, controller: pd, env: sb3_convection/DDC-v0}
