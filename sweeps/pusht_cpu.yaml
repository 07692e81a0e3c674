# The paper's main comparison at CPU scale (about 70 minutes on 2 cores): LeWM vs DA-LeWM on PushT
# with the `small` preset, 10 epochs of 400 scripted-expert episodes (2,570 steps of batch 64),
# the checkpoints after epochs 5 and 10 evaluated online with the full CEM (300 x 30) and measured by
# Plan-Real and CEM-stage Spearman on the paper's pair counts.
#   orchestrator sweep sweeps/pusht_cpu.yaml --store runs/pusht_cpu
name: pusht_cpu
description: PushT, small preset, LeWM vs DA-LeWM over 10 epochs (about 2600 CPU training steps)
task: pusht
preset: small
dataset:
  episodes: 400
  seed: 0
variants:
  lewm: {}
  dalewm: {}
baseline: lewm
train:
  seeds: [0]
  epochs: 10
  checkpoints: [5, 10]
  max_val_steps: 20
evaluate:
  episodes: 20
  seeds: [0, 1, 2]
  budget: 50
  cem: {samples: 300, iterations: 30, elites: 30, horizon: 5, receding_horizon: 5, var_scale: 1.0}
diagnostics:
  run: [plan_real, cem_stage, cost_range_ratio, disp_action_spearman, probes, margin]
  seed: 0
  plan_real_pairs: 30
  candidates: 64
  cem_pairs: 15
  stage_candidates: 64
resources:
  sim_workers: 1
  train_cpus: 1
  gpus_per_train: 0
  model_server_gpus: 0
