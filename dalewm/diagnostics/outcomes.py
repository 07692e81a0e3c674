"""Real outcomes of candidate plans: simulator rollouts from each pair's start state, scored vs its goal.

The real cost of a candidate is ``task.task_cost(s_H, s_g)`` of the state s_H reached after its
H x 5 raw actions (``ActionNormalizer.to_raw`` of the z-scored blocks, clipped to the action box) from
the pair's start state, against the pair's goal state (the dataset row start + 24): the unweighted L2
on the task's diagnostic state, never shown to the planner.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dalewm.data.normalization import ActionNormalizer
from dalewm.diagnostics.access import RealWorld


@dataclass(frozen=True)
class RealOutcome:
    cost: np.ndarray              # (P, N) real costs
    final_task_state: np.ndarray  # (P, N, Dt) diagnostic state after the candidate's raw actions


class PendingOutcome:
    """Rollouts in flight; ``result()`` waits for the final states and scores them."""

    def __init__(self, real: RealWorld, pending, goal_states: np.ndarray, shape: tuple[int, int]):
        self._real, self._pending, self._goal, self._shape = real, pending, goal_states, shape

    def result(self) -> RealOutcome:
        final = np.asarray(self._pending.result(), dtype=np.float64)
        p, n = self._shape
        cost = self._real.task_cost(final, self._goal).reshape(p, n)
        return RealOutcome(cost, self._real.task_state(final).reshape(p, n, -1))


def submit_outcomes(real: RealWorld, normalizer: ActionNormalizer, start_states: np.ndarray,
                    goal_states: np.ndarray, candidates: np.ndarray) -> PendingOutcome:
    """Roll out candidates (P, N, H, block_dim) from start_states (P, Ds); score against goal_states (P, Ds)."""
    candidates = np.asarray(candidates)
    if candidates.ndim != 4 or candidates.shape[0] != len(start_states) or len(goal_states) != len(start_states):
        raise ValueError(f"candidates must be (P, N, H, block_dim) for P = {len(start_states)} pairs, "
                         f"got {candidates.shape}")
    p, n = candidates.shape[:2]
    raw = normalizer.to_raw(candidates.astype(np.float64))          # (P, N, H * 5, A)
    raw = raw.reshape(p * n, *raw.shape[2:])
    states = np.repeat(np.asarray(start_states, dtype=np.float64), n, axis=0)
    goals = np.repeat(np.asarray(goal_states, dtype=np.float64), n, axis=0)
    return PendingOutcome(real, real.final_states(states, raw), goals, (p, n))
