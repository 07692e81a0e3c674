"""Training pieces behind dalewm.train.fit: the config, the seeded data order, the Lightning module,
the schedule and the per-epoch recorder.

Import them from their modules (``dalewm.training.config``, ``dalewm.training.module``, ...): this package
imports nothing itself, so reading a TrainConfig (the CLI, sweep files, the orchestrator) never loads
Lightning or torch.
"""
