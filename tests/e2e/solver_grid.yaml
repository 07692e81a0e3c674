# A two-solver grid at tiny size for tests/e2e/test_solver_grid_sweep.py: LeWM and DA-LeWM on TwoRoom, every
# checkpoint and the oracle planned by a CEM and an iCEM that score the same 48 candidates per plan
# (CEM 16 x 3; iCEM 20 + 16 + 12 fresh samples, no kept elites), CEM-stage Spearman with each.
name: solver_grid
description: tiny two-solver grid (CEM, iCEM) end to end
task: tworoom
preset: tiny
dataset:
  episodes: 80          # 8 held-out trajectories: one per evaluation episode or pair
  max_steps: 60
  seed: 0
variants:
  lewm: {}
  dalewm: {}
baseline: lewm
train:
  seeds: [0]
  epochs: 1
  max_steps_per_epoch: 15
  max_val_steps: 2
evaluate:
  episodes: 2
  seeds: [0, 1]
  budget: 50
  references: [oracle, greedy]
  solver:
    - {kind: cem, samples: 16, iterations: 3, elites: 4}
    - {kind: icem, samples: 20, iterations: 3, elites: 4, keep_elites_fraction: 0.0}
diagnostics:
  run: [plan_real, cem_stage]
  seed: 0
  plan_real_pairs: 3
  candidates: 8
  cem_pairs: 3
  stage_candidates: 8
resources:
  sim_workers: 1
  train_cpus: 1
  gpus_per_train: 0
  model_server_gpus: 0
