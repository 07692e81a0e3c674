"""Fixed (start, goal) selections from the held-out split: evaluation episodes and diagnostic pairs.

A selection depends only on the dataset, the split, its purpose and a seed, never on the model, so
every variant is evaluated on the same episodes and measured on the same pairs (paired tests).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dalewm.data.dataset import Dataset

GOAL_OFFSET = 24  # the goal is row start + 24 (the end-exclusive 25-row goal clip of the paper)

_PURPOSE = {"evaluate": 1, "plan_real": 2, "cem_stage": 3, "probes": 4, "disp_action": 5, "margin": 6,
            "elite_geometry": 7, "cost_range": 8}


@dataclass(frozen=True)
class StartGoal:
    """One (start, goal) pair: a held-out episode, its start step and goal step (start + offset)."""

    episode: int
    start: int
    goal: int


def select_start_goals(ds: Dataset, episodes: np.ndarray, n: int, seed: int, purpose: str,
                       offset: int = GOAL_OFFSET) -> list[StartGoal]:
    """``n`` (start, goal) pairs drawn from ``episodes`` (without replacement while enough exist)."""
    if purpose not in _PURPOSE:
        raise ValueError(f"unknown selection purpose {purpose!r}")
    if n <= 0:
        raise ValueError(f"the number of {purpose} pairs must be positive, got {n}")
    eligible = [(int(e), t) for e in np.asarray(episodes) for t in range(int(ds.episode_length[e]) - offset)]
    if not eligible:
        raise ValueError(f"no held-out episode is longer than the goal offset {offset}")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), _PURPOSE[purpose]]))
    idx = rng.choice(len(eligible), size=n, replace=n > len(eligible))
    return [StartGoal(eligible[i][0], eligible[i][1], eligible[i][1] + offset) for i in idx]


def as_array(pairs: list[StartGoal]) -> np.ndarray:
    """(n, 3) int64 [episode, start, goal] rows, the form stored with every result."""
    return np.asarray([(p.episode, p.start, p.goal) for p in pairs], dtype=np.int64).reshape(-1, 3)
