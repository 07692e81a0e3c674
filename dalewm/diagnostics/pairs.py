"""Diagnostic (start, goal) pairs with everything a diagnostic needs of them, read once from the dataset.

Why: every variant must be measured on the same pairs (paired tests), so a pair set is a function of
(dataset, held-out episodes, n, seed, purpose) only (``dalewm.data.episodes.select_start_goals``), and
it is stored with the result as [episode, start, goal] rows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dalewm.data.dataset import Dataset
from dalewm.data.episodes import StartGoal, as_array, select_start_goals
from dalewm.observations import Observations
from dalewm.results import StageResult

PAIR_FIELDS = ("episode", "start", "goal")


@dataclass(frozen=True)
class PairSet:
    pairs: list[StartGoal]
    start: Observations       # (P, ...) start frames and full simulator states
    goal: Observations        # (P, ...) goal frames and states
    start_state: np.ndarray   # (P, Ds) float64, = start.state
    goal_state: np.ndarray    # (P, Ds) float64, = goal.state

    def __len__(self) -> int:
        return len(self.pairs)

    def as_array(self) -> np.ndarray:
        return as_array(self.pairs)

    def take(self, index) -> "PairSet":
        index = np.arange(len(self))[index]
        return PairSet([self.pairs[i] for i in index], self.start.take(index), self.goal.take(index),
                       self.start_state[index], self.goal_state[index])


def add_pairs(result: StageResult, pairs_array: np.ndarray) -> None:
    """Store the measured pairs with a result: 'pairs' (pair, pair_field) = [episode, start, goal] rows."""
    result.add_array("pairs", ("pair", "pair_field"), np.asarray(pairs_array, dtype=np.int64))
    result.attrs["pair_fields"] = list(PAIR_FIELDS)


def observations(ds: Dataset, rows: np.ndarray) -> Observations:
    rows = np.asarray(rows, dtype=np.int64)
    return Observations(ds.frames(rows), ds.state[rows].copy())


def load_pairs(ds: Dataset, episodes: np.ndarray, n: int, seed: int, purpose: str) -> PairSet:
    """``n`` fixed pairs from the held-out ``episodes`` for ``purpose`` ('plan_real', 'cem_stage', ...)."""
    pairs = select_start_goals(ds, episodes, n, seed, purpose)
    start_rows = np.asarray([ds.row(p.episode, p.start) for p in pairs])
    goal_rows = np.asarray([ds.row(p.episode, p.goal) for p in pairs])
    start, goal = observations(ds, start_rows), observations(ds, goal_rows)
    return PairSet(pairs, start, goal, start.state, goal.state)
