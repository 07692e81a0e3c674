# Everything at tiny size: two tasks (TwoRoom, and Reacher for the MuJoCo path), LeWM vs DA-LeWM,
# two epochs with both checkpoints evaluated and diagnosed, and the aggregate report at the end.
# On 2 cores: `orchestrator sweep sweeps/smoke.yaml --store runs/smoke` finishes in a few minutes.
name: smoke
description: tiny end-to-end sweep (collect, train, evaluate, diagnose, aggregate, report)
tasks: [tworoom, reacher]
preset: tiny
dataset:
  episodes: {tworoom: 80, reacher: 80}   # 8 held-out trajectories: one per evaluation episode or pair
  max_steps: {tworoom: 60, reacher: 60}
  seed: 0
variants:
  lewm: {}
  dalewm: {}
baseline: lewm
train:
  seeds: [0]
  epochs: 2
  checkpoints: all
  max_steps_per_epoch: 15
  max_val_steps: 2
evaluate:
  episodes: 3
  seeds: [0, 1]
  budget: 50
  solver: {samples: 32, iterations: 3, elites: 4, horizon: 5, receding_horizon: 5, var_scale: 1.0}
diagnostics:
  run: [plan_real, cem_stage, probes, cost_range_ratio, disp_action_spearman, elite_geometry, margin]
  seed: 0
  plan_real_pairs: 4
  candidates: 8
  cem_pairs: 3
  stage_candidates: 8
  probe_max_transitions: 300
  disp_max_transitions: 300
  calibration: {tworoom: [0, 4]}   # the noisy oracle at two prediction errors (px), through every diagnostic
resources:
  sim_workers: 1
  train_cpus: 1
  gpus_per_train: 0
  model_server_gpus: 0
