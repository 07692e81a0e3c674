# Planners on TwoRoom at CPU scale: the LeWM and DA-LeWM checkpoints of tworoom_cpu.yaml (the same
# dataset, variants and training, so the same jobs: on the same store this sweep trains nothing) and
# the oracle, each planned by CEM, iCEM, MPPI and the gradient solver, and DA-LeWM also by CEM started
# from its goal-action head (goal_start). The gradient solver cannot plan the oracle (a simulator has
# no gradient) and the oracle and LeWM have no goal-action head, so those pairs are not evaluated.
# The CEM entry is tworoom_cpu.yaml's planner, so its evaluations and diagnoses are reused too.
#
# Matched budgets: every solver scores 9,000 candidates per plan (candidates_per_plan), the paper's
# CEM 300 x 30: MPPI 300 x 30; iCEM's decaying populations, 1,624 fresh samples at iteration 0, 30
# iterations, its 9 kept elites scored again each iteration, sum to 8,998; the gradient solver 300
# restarts x 30 steps (each of its 29 updates adds a backward pass through the predictor, not counted
# as candidates). The plan horizon and the MPC stride are the same for all (5 blocks, replanning
# after 5). CEM-stage Spearman is measured with each sampling solver's own path (rounds 0, 15, last).
#   orchestrator sweep sweeps/planners_tworoom.yaml --store runs/tworoom_cpu
#   orchestrator compare --store runs/tworoom_cpu --baseline-solver cem --metric online_success
name: planners_tworoom
description: TwoRoom, small preset, LeWM and DA-LeWM (tworoom_cpu's checkpoints) and the oracle planned by CEM, iCEM, MPPI, gradient and goal-started CEM at 9,000 candidates per plan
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
  solver:
    - {kind: cem, samples: 300, iterations: 30, elites: 30, horizon: 5, receding_horizon: 5, var_scale: 1.0}
    - {kind: icem, samples: 1624, iterations: 30, elites: 30, horizon: 5, receding_horizon: 5}
    - {kind: mppi, samples: 300, iterations: 30, elites: 30, horizon: 5, receding_horizon: 5}
    - {kind: gradient, restarts: 300, steps: 30, horizon: 5, receding_horizon: 5}
    - {kind: cem, samples: 300, iterations: 30, elites: 30, horizon: 5, receding_horizon: 5, var_scale: 1.0,
       goal_start: true}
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
