# Before any model is judged: are the CPU experiments' tasks solvable, where are their floors, and what
# does each diagnostic score for a model with a known error? No training. On the datasets of
# sweeps/pusht_cpu.yaml and sweeps/tworoom_cpu.yaml (same collection, so the same ids and episodes), the
# references (oracle, greedy, random) on their evaluation episodes, and the noisy oracle (the simulator
# with N(0, sigma^2) px of error on every predicted coordinate) through every diagnostic at
# sigma 0, 1, 2, 4, 8 px, on the experiments' own pair counts and seed.
#   orchestrator sweep sweeps/calibration_cpu.yaml --store runs/calibration_cpu
name: calibration_cpu
description: PushT and TwoRoom references and noisy-oracle calibration of every diagnostic (no training)
tasks: [pusht, tworoom]
preset: small
dataset:
  episodes: 700
  seed: 0
variants: {}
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
resources:
  sim_workers: 1
  collect_workers: 2
  gpus_per_train: 0
  model_server_gpus: 0
