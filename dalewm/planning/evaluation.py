"""EvaluationConfig: one online closed-loop MPC evaluation (SPEC section 7).

Which held-out episodes are played (``episodes`` per evaluation seed, each from its own trajectory:
``dalewm.data.episodes``), how many raw steps each may take and how every plan is made (``solver``: CEM, iCEM, MPPI or gradient,
``dalewm.planning.solver_configs``).
A sweep's ``evaluate`` section embeds it, an evaluate job carries it to the workers and
``orchestrator evaluate`` generates its flags from it.
"""

from __future__ import annotations

from pydantic import Field, NonNegativeInt, model_validator

from dalewm.config import Config
from dalewm.planning.solver_configs import CEMConfig
from dalewm.planning.solvers import SolverConfig

BUDGET = 50  # raw steps per evaluation episode (the protocol's; dalewm.planning.mpc plays it)


class EvaluationConfig(Config):
    """Online MPC evaluation: episodes, evaluation seeds, step budget and the planner."""

    episodes: int = 50
    """episodes per evaluation seed"""
    seeds: list[NonNegativeInt] = Field(default_factory=lambda: [0, 1, 2])
    """evaluation seeds (each selects its own held-out trajectories, disjoint across seeds)"""
    budget: int = BUDGET
    """raw environment steps per episode (the paper's protocol: 50)"""
    solver: SolverConfig = Field(default_factory=CEMConfig)
    """the planner: {kind: cem | icem | mppi | gradient, ...its fields} (dalewm.planning.solvers);
    the default is the paper's CEM 300 x 30"""
    warm_start: bool = False
    """start every replan from the previous plan shifted by the executed blocks (the paper does not)"""

    @model_validator(mode="after")
    def _check(self):
        if self.episodes < 1:
            raise ValueError(f"episodes: must be at least 1, got {self.episodes}")
        if self.budget < 1:
            raise ValueError(f"budget: must be at least 1, got {self.budget}")
        if not self.seeds or len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"seeds: must list distinct seeds, got {self.seeds}")
        return self
