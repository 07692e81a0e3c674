"""Uniform random actions in a task's action box: the exploration policy for any task (Reacher data)."""

from __future__ import annotations

import numpy as np


class RandomPolicy:
    """Policy protocol: ``reset(task, episode_seed)``, ``act(task, state) -> raw action``.

    Actions are uniform in [task.action_low, task.action_high]; the stream depends on
    (seed, episode_seed) only, so an episode is the same in every worker.
    """

    def __init__(self, seed: int = 0):
        self.seed = int(seed)
        self._rng = np.random.default_rng(self.seed)

    def reset(self, task, episode_seed: int) -> None:
        self._rng = np.random.default_rng(np.random.SeedSequence([self.seed, int(episode_seed)]))

    def act(self, task, state: np.ndarray) -> np.ndarray:
        return self._rng.uniform(np.asarray(task.action_low, dtype=np.float64),
                                 np.asarray(task.action_high, dtype=np.float64))
