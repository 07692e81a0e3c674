# The TwoRoom CPU experiment with 5 training seeds (tworoom_cpu.yaml had 3): LeWM vs DA-LeWM, `small`
# preset, 700 expert episodes, 2 epochs of 300 steps of batch 64 per seed, the last checkpoint evaluated
# with the paper's CEM beside the references and diagnosed on the paper's pair counts, and the
# noisy-oracle calibration of every diagnostic on the same pairs (the jobs of calibration_cpu.yaml: run
# on that store, they are reused). Primary endpoints, declared before the run: online success and
# Plan-Real; `--dry-run` states what 5 seeds can detect. About 2 hours on 2 cores (the 3-seed run's
# 930 s per training, two at a time, plus evaluation).
#   orchestrator sweep sweeps/tworoom_cpu5.yaml --store runs/calibration_cpu
name: tworoom_cpu5
description: TwoRoom, small preset, LeWM vs DA-LeWM, 5 training seeds of 600 CPU training steps, with the noisy-oracle calibration
task: tworoom
preset: small
dataset:
  episodes: 700
  seed: 0
variants:
  lewm: {}
  dalewm: {}
baseline: lewm
train:
  seeds: [0, 1, 2, 3, 4]
  epochs: 2
  checkpoints: last
  max_steps_per_epoch: 300
  max_val_steps: 20
evaluate:
  episodes: 20
  seeds: [0, 1]
  budget: 50
  references: [oracle, greedy, random]
  solver: {samples: 300, iterations: 30, elites: 30, horizon: 5, receding_horizon: 5, var_scale: 1.0}
diagnostics:
  run: [plan_real, cem_stage, cost_range_ratio, disp_action_spearman, probes, margin, elite_geometry]
  seed: 0
  plan_real_pairs: 30
  candidates: 64
  cem_pairs: 15
  stage_candidates: 64
  calibration: [0, 1, 2, 4, 8]
analysis:
  primary: [online_success, plan_real_spearman]
resources:
  sim_workers: 1
  collect_workers: 2
  train_cpus: 1
  gpus_per_train: 0
  model_server_gpus: 0
