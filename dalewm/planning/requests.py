"""One plan request (a start, a goal, a seed, a CEM configuration) and its result, as plain data.

They are what simulation workers send to the model server and what the local planner takes, so a
plan is the same whether it is computed in-process or on the server (``dalewm.planning.planner``).
A request carries the action decoder its plan will be executed with (the model's action statistics
and the task's action box): the planner projects every candidate onto that box before the model
scores it (``dalewm.planning.projection``), so the model scores exactly the actions that run.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dalewm.data.normalization import ActionNormalizer
from dalewm.observations import Observations
from dalewm.planning.cem import CEMConfig


@dataclass(frozen=True)
class PlanRequest:
    """Plan from ``start`` to ``goal`` (one row each) with CEM seeded by ``seed``."""

    start: Observations
    goal: Observations
    seed: int
    cem: CEMConfig = CEMConfig()
    snapshot_iters: tuple[int, ...] = ()
    """CEM iterations whose whole population (candidates, latent costs) comes back in the result."""
    normalizer: ActionNormalizer = field(kw_only=True)
    """The decoder the plan is executed with (``task_normalizer(task, model norm)``): the action box
    every candidate is projected onto before it is scored."""

    def __post_init__(self):
        if len(self.start) != 1 or len(self.goal) != 1:
            raise ValueError(f"a plan request has one start and one goal row, "
                             f"got {len(self.start)} and {len(self.goal)}")
        if not isinstance(self.normalizer, ActionNormalizer):
            raise ValueError(f"a plan request needs the ActionNormalizer its plan is executed with, "
                             f"got {type(self.normalizer).__name__}")
        object.__setattr__(self, "snapshot_iters", tuple(int(i) for i in self.snapshot_iters))


@dataclass
class PlanResult:
    """The plan (final CEM mean) with the final elites, their latent costs and predicted final latents."""

    plan: np.ndarray           # (H, block_dim) float32, z-scored action blocks (projected: executable as is)
    elites: np.ndarray         # (E, H, block_dim) float32, cheapest first (projected)
    elite_costs: np.ndarray    # (E,) float64 latent costs of the elites
    elite_latents: np.ndarray  # (E, D) float64 predicted final latents of the elites
    snapshots: dict[int, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    """iteration -> (projected candidates (S, H, block_dim), latent costs (S,)) for the requested iterations."""
