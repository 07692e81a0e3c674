"""The action decoder of a planner: a model's action statistics with the task's action box."""

from __future__ import annotations

import numpy as np

from dalewm.data.normalization import ActionNormalizer, NormStats

FRAMESKIP = 5  # raw actions per model action block


def task_normalizer(task, norm: NormStats, frameskip: int = FRAMESKIP) -> ActionNormalizer:
    """Decodes z-scored blocks into raw actions clipped to ``task``'s box (and encodes them back)."""
    normalizer = ActionNormalizer(np.asarray(norm.action_mean, dtype=np.float64),
                                  np.asarray(norm.action_std, dtype=np.float64),
                                  np.asarray(task.action_low, dtype=np.float64),
                                  np.asarray(task.action_high, dtype=np.float64), int(frameskip))
    if normalizer.raw_dim != task.action_dim:
        raise ValueError(f"{task.name}: action statistics have {normalizer.raw_dim} dimensions, "
                         f"the task's actions {task.action_dim}")
    return normalizer
