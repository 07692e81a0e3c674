# The five variants on PushT after one epoch (paper sections 4.2-4.4, appendices B, E, F):
# online success, Plan-Real and CEM-stage Spearman, probes, cost-range ratio, ||dz|| vs ||a||,
# elite geometry and the soft-margin check. `--preset small` runs it at CPU scale.
name: variants
description: LeWM, No-SIGReg, Inverse-only, All-heads and DA-LeWM on PushT, every diagnostic
task: pusht
preset: paper
dataset:
  episodes: 1600                 # 160 held-out trajectories: 3 evaluation seeds x 50 episodes, one trajectory each
  seed: 0
variants:
  lewm: {}
  no_sigreg: {}
  inverse_only: {}
  all_heads: {}
  dalewm: {}
baseline: lewm
train:
  seeds: [0]
  epochs: 1
  checkpoints: last
evaluate:
  episodes: 50
  seeds: [0, 1, 2]
  budget: 50
  solver: {samples: 300, iterations: 30, elites: 30, horizon: 5, receding_horizon: 5, var_scale: 1.0}
diagnostics:
  run: [plan_real, cem_stage, probes, cost_range_ratio, disp_action_spearman, elite_geometry, margin]
  seed: 0
  plan_real_pairs: 30
  candidates: 64
  cem_pairs: 15
  disp_max_transitions: 38400
resources:
  sim_workers: 8
  train_cpus: 4
  gpus_per_train: 1
  model_server_gpus: 0.5
