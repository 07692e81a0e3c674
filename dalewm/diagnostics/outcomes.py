"""Real outcomes of candidate plans: simulator rollouts from each pair's start state, scored vs its goal.

The real costs of a candidate are those of the state s_H reached after its H x 5 raw actions
(``ActionNormalizer.to_raw`` of the z-scored blocks; candidates are projected onto the action box
before anything scores them, so nothing is clipped here) from the pair's start state, against the
pair's goal state (the dataset row start + 24), under every real cost the task has
(``dalewm.envs.real_costs``): ``paper``, the unweighted L2 on the task's diagnostic state, and on
PushT also ``pose`` and ``block``; and under the task's reference costs (PushT: ``agent``). None of
them is shown to the planner.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dalewm.data.normalization import ActionNormalizer
from dalewm.diagnostics.access import RealWorld
from dalewm.envs.real_costs import PAPER


@dataclass(frozen=True)
class RealOutcome:
    costs: dict[str, np.ndarray]  # real cost name -> (P, N) real costs, ``paper`` first
    final_task_state: np.ndarray  # (P, N, Dt) diagnostic state after the candidate's raw actions
    reference_costs: dict[str, np.ndarray] = field(default_factory=dict)  # reference cost name -> (P, N)

    @property
    def cost(self) -> np.ndarray:
        """The paper's real cost (P, N)."""
        return self.costs[PAPER]


class PendingOutcome:
    """Rollouts in flight; ``result()`` waits for the final states and scores them."""

    def __init__(self, real: RealWorld, pending, goal_states: np.ndarray, shape: tuple[int, int]):
        self._real, self._pending, self._goal, self._shape = real, pending, goal_states, shape

    def result(self) -> RealOutcome:
        final = np.asarray(self._pending.result(), dtype=np.float64)
        p, n = self._shape
        def score(name: str) -> np.ndarray:
            return np.asarray(self._real.real_cost(name, final, self._goal), dtype=np.float64).reshape(p, n)
        return RealOutcome({name: score(name) for name in self._real.real_costs},
                           self._real.task_state(final).reshape(p, n, -1),
                           {name: score(name) for name in getattr(self._real, "reference_costs", ())})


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
