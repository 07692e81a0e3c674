"""One plan request (a start, a goal, a seed, a solver configuration) and its result, as plain data.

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
from dalewm.planning.solver_configs import CEMConfig
from dalewm.planning.solvers import SolverConfig


@dataclass(frozen=True)
class PlanRequest:
    """Plan from ``start`` to ``goal`` (one row each) with the solver ``solver`` seeded by ``seed``."""

    start: Observations
    goal: Observations
    seed: int
    solver: SolverConfig = CEMConfig()
    snapshot_iters: tuple[int, ...] = ()
    """solver rounds whose whole population (candidates, latent costs) comes back in the result"""
    init_mean: np.ndarray | None = None
    """(H, block_dim) z-scored: where the solver's proposal starts (a warm start); None: at 0"""
    init_elites: np.ndarray | None = None
    """(K, H', block_dim) z-scored, 1 <= H' <= H, cheapest first: the last plan's elites shifted by the
    executed blocks, joining an iCEM's first population (``ICEMConfig.shift_elites``); None: none"""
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
        if self.init_mean is not None:
            mean = np.asarray(self.init_mean, dtype=np.float32)
            if mean.shape != (self.solver.horizon, self.normalizer.block_dim):
                raise ValueError(f"a plan request's init_mean has shape {mean.shape}, expected "
                                 f"{(self.solver.horizon, self.normalizer.block_dim)}")
            object.__setattr__(self, "init_mean", mean)
        if self.init_elites is not None:
            if not getattr(self.solver, "shift_elites", False):
                raise ValueError(f"a plan request's init_elites need a solver that carries elites (icem with "
                                 f"shift_elites); this one is {self.solver.kind}")
            elites = np.asarray(self.init_elites, dtype=np.float32)
            if (elites.ndim != 3 or len(elites) < 1 or elites.shape[2] != self.normalizer.block_dim
                    or not 1 <= elites.shape[1] <= self.solver.horizon):
                raise ValueError(f"a plan request's init_elites have shape {elites.shape}, expected "
                                 f"(K >= 1, 1..{self.solver.horizon}, {self.normalizer.block_dim})")
            object.__setattr__(self, "init_elites", elites)


@dataclass
class PlanResult:
    """The plan with the last round's elites, their latent costs and predicted final latents."""

    plan: np.ndarray           # (H, block_dim) float32, z-scored action blocks (projected: executable as is)
    elites: np.ndarray         # (E, H, block_dim) float32, cheapest first (projected)
    elite_costs: np.ndarray    # (E,) float64 latent costs of the elites
    elite_latents: np.ndarray  # (E, D) float64 predicted final latents of the elites
    snapshots: dict[int, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    """round -> (projected candidates (S, H, block_dim), latent costs (S,)) for the requested rounds."""
