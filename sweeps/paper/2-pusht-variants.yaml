# The paper's results, file 2 of 5: the five variants on PushT after one epoch, 3 training seeds.
# fig:probe-vs-online and appendix C.1 (tab:probe-online: probes against online success), Table 2
# (tab:plan-real-pusht: Plan-Real Spearman, 30 pairs x 64 candidates), Table 3 (tab:cem-elite: CEM-stage
# Spearman at iterations 0 / 15 / 29, 15 pairs, CEM 300 x 30), appendix B (fig:geom: ||dz|| against ||a||
# on up to 38,400 held-out transitions), appendix E (tab:elite-geom) and appendix F (tab:corollary-check,
# the soft-margin check, on the 30 Plan-Real pairs where the paper used 20). On PushT every Spearman
# diagnostic is measured against both real costs (paper, pose).
name: paper-2-pusht-variants
description: "Paper fig:probe-vs-online, Tables 2 and 3, appendices B, C.1, E, F: the five variants on PushT after one epoch, 3 training seeds"
task: pusht
preset: paper
dataset:
  episodes: 1600                 # 160 held-out trajectories: 3 evaluation seeds x 50 episodes, one trajectory each
  seed: 0
variants:
  lewm: {}
  no_sigreg: {}
  inverse_only: {}
  all_heads: {}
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
