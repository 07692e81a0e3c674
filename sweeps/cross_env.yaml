# Short-budget control across environments (paper sections 4.2 and 4.5, appendix H scope):
# one epoch, four variants, all four tasks. Cube's Spearman is reported with its undefined and
# low-support pair counts instead of a mean; its success and cost-range ratio are reported as usual.
name: cross_env
description: LeWM, No-SIGReg, Inverse-only and DA-LeWM on PushT, TwoRoom, Reacher and Cube after one epoch
tasks: [pusht, tworoom, reacher, cube]
preset: paper
dataset:
  episodes: {pusht: 1600, tworoom: 1600, reacher: 1600, cube: 1600}   # 160 held-out: 3 x 50 episodes, one trajectory each
  seed: 0
variants:
  lewm: {}
  no_sigreg: {}
  inverse_only: {}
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
  run: [plan_real, cem_stage, cost_range_ratio]
  seed: 0
resources:
  sim_workers: 8
  train_cpus: 4
  gpus_per_train: 1
  model_server_gpus: 0.5
