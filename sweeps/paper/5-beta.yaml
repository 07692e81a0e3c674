# The paper's results, file 5 of 5: appendix C.2 (app:beta-sweep), the goal-action weight beta (0.03, 0.1, 0.3) on PushT
# (online success; Plan-Real and CEM-stage Spearman) and on Reacher (beta 0.3 regresses there; appendix G's
# DA-LeWM beta = 0.3 row), one epoch, 3 training seeds. LeWM and DA-LeWM at beta 0.1 are the jobs of
# files 2 and 3.
name: paper-5-beta
description: "Paper appendix C.2: DA-LeWM at beta 0.03, 0.1, 0.3 against LeWM on PushT and Reacher after one epoch, 3 training seeds"
tasks: [pusht, reacher]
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
  solver: {kind: cem, samples: 300, iterations: 30, elites: 30, horizon: 5, receding_horizon: 5, var_scale: 1.0}
  references: [oracle, greedy, random]
diagnostics:
  run: [plan_real, cem_stage, probes, cost_range_ratio, disp_action_spearman, elite_geometry, margin]
  seed: 0
  plan_real_pairs: 30
  candidates: 64
  cem_pairs: 15
  stage_candidates: 64
  disp_max_transitions: 38400
resources:
  sim_workers: 8
  train_cpus: 4
  gpus_per_train: 1
  model_server_gpus: 0.5
