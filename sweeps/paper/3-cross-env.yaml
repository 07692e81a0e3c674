# The paper's results, file 3 of 5: Table 4 (tab:cross-env), short-budget control across environments (PushT, Reacher,
# Cube) after one epoch, 3 training seeds; appendix G (Reacher's Plan-Real and CEM-stage Spearman; Cube's
# tie-dominated real costs, reported as undefined / low-support counts) and Cube's No-SIGReg cost-range
# contraction. The PushT jobs are those of 2-pusht-variants.yaml (same configuration: run once).
name: paper-3-cross-env
description: "Paper Table 4 (tab:cross-env) and appendix G: LeWM, No-SIGReg, Inverse-only and DA-LeWM on PushT, Reacher and Cube after one epoch, 3 training seeds"
tasks: [pusht, reacher, cube]
preset: paper
dataset:
  episodes: 1600                 # 160 held-out trajectories: 3 evaluation seeds x 50 episodes, one trajectory each
  seed: 0
variants:
  lewm: {}
  no_sigreg: {}
  inverse_only: {}
  dalewm: {}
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
