# The paper's results, file 4 of 5: fig:training-dynamics and appendix H, LeWM against DA-LeWM over the
# first ten epochs of a 100-epoch schedule on all four tasks, every checkpoint evaluated online (50
# episodes x 3 evaluation seeds each), 3 training seeds where the paper had one; Table 5
# (tab:external-reference) takes DA-LeWM at epoch 10 and the random reference from it (its PLDM, DINO-WM
# and LeWM rows are published numbers, not run here). Dataset, evaluation and resources are those of the
# one-epoch files, so the datasets and the reference evaluations are shared with them.
name: paper-4-learning-curve
description: "Paper fig:training-dynamics, Table 5 and appendix H: online success at epochs 1..10 of a 100-epoch schedule, LeWM vs DA-LeWM on every task, 3 training seeds"
tasks: [pusht, tworoom, reacher, cube]
preset: paper
dataset:
  episodes: 1600                 # 160 held-out trajectories: 3 evaluation seeds x 50 episodes, one trajectory each
  seed: 0
variants:
  lewm: {}
  dalewm: {}
baseline: lewm
train:
  seeds: [0, 1, 2]
  epochs: 10
  schedule_epochs: 100           # the paper trains on a 100-epoch schedule and analyses the first ten checkpoints
  checkpoints: all
evaluate:
  episodes: 50
  seeds: [0, 1, 2]
  budget: 50
  solver: {kind: cem, samples: 300, iterations: 30, elites: 30, horizon: 5, receding_horizon: 5, var_scale: 1.0}
  references: [oracle, greedy, random]
resources:
  sim_workers: 8
  train_cpus: 4
  gpus_per_train: 1
  model_server_gpus: 0.5
