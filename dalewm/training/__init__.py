"""Training pieces behind dalewm.train.fit: the config, the seeded data order, the Lightning module,
the schedule and the per-epoch recorder."""

from dalewm.training.config import TrainConfig
from dalewm.training.module import NonFiniteLossError

__all__ = ["TrainConfig", "NonFiniteLossError"]
