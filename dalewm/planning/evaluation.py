"""EvaluationConfig: one online closed-loop MPC evaluation (SPEC section 7).

Which held-out episodes are played (``episodes`` per evaluation seed, each from its own trajectory:
``dalewm.data.episodes``), how many raw steps each may take and how every plan is made (``cem``).
A sweep's ``evaluate`` section embeds it, an evaluate job carries it to the workers and
``orchestrator evaluate`` generates its flags from it.
"""

from __future__ import annotations

from pydantic import Field, NonNegativeInt, model_validator

from dalewm.config import Config
from dalewm.planning.cem import CEMConfig
from dalewm.planning.mpc import BUDGET


class EvaluationConfig(Config):
    """Online MPC evaluation: episodes, evaluation seeds, step budget and the planner's sizes."""

    episodes: int = 50
    """episodes per evaluation seed"""
    seeds: list[NonNegativeInt] = Field(default_factory=lambda: [0, 1, 2])
    """evaluation seeds (each selects its own held-out trajectories, disjoint across seeds)"""
    budget: int = BUDGET
    """raw environment steps per episode (the paper's protocol: 50)"""
    cem: CEMConfig = Field(default_factory=CEMConfig)
    """the planner: dalewm.planning.cem.CEMConfig (samples, iterations, elites, var_scale, horizon,
    receding_horizon, keep_mean)"""

    @model_validator(mode="after")
    def _check(self):
        if self.episodes < 1:
            raise ValueError(f"episodes: must be at least 1, got {self.episodes}")
        if self.budget < 1:
            raise ValueError(f"budget: must be at least 1, got {self.budget}")
        if not self.seeds or len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"seeds: must list distinct seeds, got {self.seeds}")
        return self
