# Goal-action weight sensitivity on PushT (paper appendix C, with 3 training seeds instead of one).
# Paper scale needs a GPU; `orchestrator sweep sweeps/beta.yaml --preset small` runs it at CPU scale.
name: beta
description: PushT online success and Plan-Real / CEM-stage Spearman of DA-LeWM at beta 0.03, 0.1, 0.3 vs LeWM
task: pusht
preset: paper
dataset:
  episodes: 1600                 # 160 held-out trajectories: 3 evaluation seeds x 50 episodes, one trajectory each
  seed: 0
variants:
  lewm: {}
  dalewm: {beta: [0.03, 0.1, 0.3]}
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
  run: [plan_real, cem_stage]
  seed: 0
  plan_real_pairs: 30
  candidates: 64
  cem_pairs: 15
  stage_candidates: 64
resources:
  sim_workers: 8
  train_cpus: 4
  gpus_per_train: 1
  model_server_gpus: 0.5
