# A CPU-scale experiment that can carry a claim: LeWM vs DA-LeWM on TwoRoom with the `small` preset,
# 3 training seeds, 700 expert episodes (70 held-out trajectories, of which 2 evaluation seeds x 20
# episodes use 40, each from its own trajectory), 2 epochs of 300 steps of batch 64 (sized to the
# issue's budget of about 2 hours on 2 cores: 750 steps were enough for LeWM's encoder to find the
# agent, README "Why LeWM learned so little on CPU"), the last checkpoint evaluated online with the
# paper's full CEM (300 x 30) beside the references (oracle, greedy, random) and measured by every
# diagnostic on the paper's pair counts.
#   orchestrator sweep sweeps/tworoom_cpu.yaml --store runs/tworoom_cpu
name: tworoom_cpu
description: TwoRoom, small preset, LeWM vs DA-LeWM, 3 training seeds of 600 CPU training steps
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
  seeds: [0, 1, 2]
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
resources:
  sim_workers: 1
  collect_workers: 2
  train_cpus: 1
  gpus_per_train: 0
  model_server_gpus: 0
