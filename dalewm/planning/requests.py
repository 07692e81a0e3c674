"""One plan request (a start, a goal, a seed, a CEM configuration) and its result, as plain data.

They are what simulation workers send to the model server and what the local planner takes, so a
plan is the same whether it is computed in-process or on the server (``dalewm.planning.planner``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dalewm.planning.cem import CEMConfig
from dalewm.planning.protocol import Observations


@dataclass(frozen=True)
class PlanRequest:
    """Plan from ``start`` to ``goal`` (one row each) with CEM seeded by ``seed``."""

    start: Observations
    goal: Observations
    seed: int
    cem: CEMConfig = CEMConfig()
    snapshot_iters: tuple[int, ...] = ()
    """CEM iterations whose whole population (candidates, latent costs) comes back in the result."""

    def __post_init__(self):
        if len(self.start) != 1 or len(self.goal) != 1:
            raise ValueError(f"a plan request has one start and one goal row, "
                             f"got {len(self.start)} and {len(self.goal)}")
        object.__setattr__(self, "snapshot_iters", tuple(int(i) for i in self.snapshot_iters))


@dataclass
class PlanResult:
    """The plan (final CEM mean) with the final elites, their latent costs and predicted final latents."""

    plan: np.ndarray           # (H, block_dim) float32, z-scored action blocks
    elites: np.ndarray         # (E, H, block_dim) float32, cheapest first
    elite_costs: np.ndarray    # (E,) float64 latent costs of the elites
    elite_latents: np.ndarray  # (E, D) float64 predicted final latents of the elites
    snapshots: dict[int, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    """iteration -> (candidates (S, H, block_dim), latent costs (S,)) for the requested iterations."""
