"""The result store's format: one constant that both the store (its root attribute and every record)
and the job graph (every job id hashes it) read, so neither imports the other for it."""

# Part of every job id: a new store format never reuses old results. 2: job configurations are the
# typed configs of orchestrator.job_graph (training settings gained weight_decay and logger). 3: every
# metric with per-unit values names them (``per_unit``), so readers need no table of metric names. 4: an
# evaluation names its solver (``solver: {kind, ...}`` instead of ``cem``) and whether it warm-starts.
# 5: a training job holds its preset resolved (``model``: the preset's values with the job's learning
# rate, batch size and weight decay), so an edited preset gives new ids instead of reusing checkpoints.
# 6: a training job holds its objective whole (``objective: {variant, lambda_sig, alpha, beta, reward,
# value}``, dalewm.model.objective) in place of six flat fields.
STORE_FORMAT = "dalewm-results/6"
