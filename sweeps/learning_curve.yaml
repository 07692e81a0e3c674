# Learning dynamics (paper section 4.6, appendix I): LeWM vs DA-LeWM over ten epochs on all four
# tasks, every checkpoint evaluated online (50 episodes x 3 evaluation seeds each).
name: learning_curve
description: Online success at epochs 1..10 for LeWM and DA-LeWM on every task
tasks: [pusht, tworoom, reacher, cube]
preset: paper
dataset:
  episodes: {pusht: 1600, tworoom: 1600, reacher: 1600, cube: 1600}   # 160 held-out: 3 x 50 episodes, one trajectory each
  seed: 0
variants:
  lewm: {}
  dalewm: {}
baseline: lewm
train:
  seeds: [0]
  epochs: 10
  schedule_epochs: 100   # the paper trains on a 100-epoch schedule and analyses the first ten checkpoints
  checkpoints: all
evaluate:
  episodes: 50
  seeds: [0, 1, 2]
  budget: 50
  solver: {samples: 300, iterations: 30, elites: 30, horizon: 5, receding_horizon: 5, var_scale: 1.0}
resources:
  sim_workers: 8
  train_cpus: 4
  gpus_per_train: 1
  model_server_gpus: 0.5
