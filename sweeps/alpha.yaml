# The inverse-action weight alpha, which the paper never swept: Inverse-only and DA-LeWM at
# alpha 0.03, 0.1, 0.3 against LeWM on PushT.
name: alpha
description: Sensitivity to the inverse weight alpha on PushT (not in the paper)
task: pusht
preset: paper
dataset:
  episodes: 1600                 # 160 held-out trajectories: 3 evaluation seeds x 50 episodes, one trajectory each
  seed: 0
variants:
  lewm: {}
  inverse_only: {alpha: [0.03, 0.1, 0.3]}
  dalewm: {alpha: [0.03, 0.1, 0.3]}
baseline: lewm
train:
  seeds: [0, 1, 2]
  epochs: 1
  checkpoints: last
evaluate:
  episodes: 50
  seeds: [0, 1, 2]
  budget: 50
  solver: {samples: 300, iterations: 30, elites: 30, horizon: 5, receding_horizon: 5, var_scale: 1.0}
diagnostics:
  run: [plan_real, cem_stage, disp_action_spearman]
  seed: 0
resources:
  sim_workers: 8
  train_cpus: 4
  gpus_per_train: 1
  model_server_gpus: 0.5
