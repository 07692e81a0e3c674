# The paper's results, file 1 of 5 (sweeps/paper/, run in file order into one store; see the README):
# Table 1 (tab:sigreg), the effect of removing SIGReg on PushT, TwoRoom and Reacher (online success,
# Plan-Real Spearman, cost-range ratio), one epoch, with 3 training seeds where the paper had one. Cube's
# No-SIGReg cost-range contraction is in 3-cross-env.yaml.
# The one-epoch files (1, 2, 3, 5) share their dataset, train, evaluate, diagnostics and resources
# sections exactly, so a (task, variant, seed) that two of them name is one job, run once.
name: paper-1-sigreg
description: "Paper Table 1 (tab:sigreg): LeWM vs No-SIGReg on PushT, TwoRoom and Reacher after one epoch, 3 training seeds"
tasks: [pusht, tworoom, reacher]
preset: paper
dataset:
  episodes: 1600                 # 160 held-out trajectories: 3 evaluation seeds x 50 episodes, one trajectory each
  seed: 0
variants:
  lewm: {}
  no_sigreg: {}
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
