"""The typed configuration of every planning solver, importable without torch: the settings all solvers
share (``SolverSettings``), those of the sampling solvers (``PopulationSettings``) and each solver's own
config. ``dalewm.planning.solvers`` registers each with its function and builds ``SolverConfig``, their
tagged union.

A config is what travels from a sweep file, a CLI flag or a job to the solver: the sweep schema, the
orchestrator and the CLI read it, and only the solver's own module (``dalewm.planning.cem``, ``icem``,
``mppi``, ``gradient``; dispatched by ``dalewm.planning.solvers``) imports torch to run it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

from pydantic import ConfigDict, Field, model_validator

from dalewm.config import Config

class SolverSettings(Config):
    """The settings every solver has: the plan's length and the MPC stride. Each solver's config also
    defines ``rounds`` (scoring rounds of one plan: the valid snapshot indices are 0..rounds-1) and
    ``candidates_per_plan`` (candidates scored per request in one plan: the budget solvers are matched on)."""

    horizon: int = 5
    """Action blocks per candidate (H); a block is 5 raw actions."""
    receding_horizon: int = 5
    """Blocks of the plan executed before replanning (MPC stride; 5 blocks = 25 raw actions)."""
    goal_start: bool = Field(False, exclude_if=lambda on: not on)   # off, it is left out of job ids: plans are unchanged
    """Start from the goal-action head's block: the initial proposal mean and one candidate per round;
    DA-LeWM and all_heads checkpoints only (LeWM, the other variants and the oracle have no goal head)."""

    @model_validator(mode="after")
    def _check_horizon(self):
        name = type(self).__name__
        for key in ("horizon", "receding_horizon"):
            value = getattr(self, key)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"{name}.{key} must be a positive integer, got {value!r}")
        if self.receding_horizon > self.horizon:
            raise ValueError(f"{name}.receding_horizon ({self.receding_horizon}) exceeds horizon ({self.horizon})")
        return self


class PopulationSettings(SolverSettings):
    """The settings of a sampling solver: a population of candidates scored per round."""

    samples: int = 300
    """Candidates sampled per request and iteration (N)."""
    iterations: int = 30
    """Sample / score / update rounds (K)."""
    elites: int = 30
    """Cheapest candidates of an iteration: what refits the proposal (CEM, iCEM) or is returned (E)."""

    @model_validator(mode="after")
    def _check_population(self):
        check_positive_ints(self, ("samples", "iterations", "elites"))
        if self.elites > self.samples:
            raise ValueError(f"{type(self).__name__}.elites ({self.elites}) exceeds samples ({self.samples})")
        return self

    @property
    def rounds(self) -> int:
        return self.iterations

    @property
    def candidates_per_plan(self) -> int:
        return self.samples * self.iterations


def kind_required(schema: dict) -> None:
    """A solver config's JSON Schema names its ``kind`` as required: a mapping without one is a CEM, so
    editors tell the solvers apart exactly as validation does."""
    schema.setdefault("required", []).append("kind")


def check_positive_ints(cfg: Config, names: Sequence[str]) -> None:
    """ValueError naming ``<Config>.<field>`` unless each of ``names`` is a positive integer."""
    for key in names:
        value = getattr(cfg, key)
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ValueError(f"{type(cfg).__name__}.{key} must be a positive integer, got {value!r}")


def check_positive_finite(cfg: Config, names: Sequence[str], why: str = "") -> None:
    """ValueError naming ``<Config>.<field>`` unless each of ``names`` is a positive finite number."""
    for key in names:
        value = getattr(cfg, key)
        if not 0 < value < math.inf:
            raise ValueError(f"{type(cfg).__name__}.{key} must be a positive finite number{why}, got {value!r}")


class CEMConfig(PopulationSettings):
    """Sizes of one CEM plan; the defaults are the paper's online configuration."""

    kind: Literal["cem"] = "cem"
    """Which solver this configures."""
    var_scale: float = 1.0
    """Initial proposal standard deviation in z-scored units (stable-worldmodel's ``var_scale``)."""
    keep_mean: bool = True
    """Replace the first sample of every iteration by the current mean (stable-worldmodel does)."""

    @model_validator(mode="after")
    def _check(self) -> "CEMConfig":
        if self.elites < 2:
            raise ValueError(f"CEMConfig.elites must be at least 2 (std of the elites), got {self.elites}")
        if not float(self.var_scale) > 0 or self.var_scale == float("inf"):
            raise ValueError(f"CEMConfig.var_scale must be a positive finite number, got {self.var_scale!r}")
        return self


class ICEMConfig(PopulationSettings):
    """Sizes and knobs of one iCEM plan; the defaults follow the paper (and CEMConfig for the sizes)."""

    model_config = ConfigDict(json_schema_extra=kind_required)

    kind: Literal["icem"] = "icem"
    """Which solver this configures."""
    samples: int = 300
    """Fresh candidates sampled per request at iteration 0 (N); later iterations sample fewer."""
    var_scale: float = 1.0
    """Initial proposal standard deviation in z-scored units."""
    noise_beta: float = 2.0
    """Exponent beta of the noise power spectrum ~ 1/f**beta along the horizon, in [0, 4]; 0 is white noise."""
    population_decay: float = 1.25
    """Decay gamma >= 1: iteration i samples max(2 * elites, int(samples * gamma**-i)) fresh candidates."""
    keep_elites_fraction: float = 0.3
    """Fraction in [0, 1] of the elites (rounded to a count) carried into the next iteration's population."""
    momentum: float = 0.1
    """Momentum alpha in [0, 1): mean = alpha * old mean + (1 - alpha) * elite mean, and the same for std."""
    keep_mean: bool = True
    """Replace the first fresh sample of every iteration by the current mean (paper: last iteration only)."""
    shift_elites: bool = True
    """Carry each plan's kept elites, shifted by the executed blocks, into the next MPC step's first
    population (the paper always does; whatever warm_start says, which shifts the mean). A plan that
    executes its whole horizon (receding_horizon = horizon, the project's protocol) carries nothing."""

    @model_validator(mode="after")
    def _check(self) -> "ICEMConfig":
        if self.elites < 2:
            raise ValueError(f"ICEMConfig.elites must be at least 2 (std of the elites), got {self.elites}")
        if self.samples < 2 * self.elites:
            raise ValueError(f"ICEMConfig.samples ({self.samples}) must be at least 2 * elites ({2 * self.elites}): "
                             "the population never decays below 2 * elites")
        check_positive_finite(self, ("var_scale",))
        if not 0 <= self.noise_beta <= 4:
            raise ValueError(f"ICEMConfig.noise_beta must lie in [0, 4], got {self.noise_beta!r}")
        if not 1 <= self.population_decay < math.inf:
            raise ValueError(f"ICEMConfig.population_decay must be a finite number >= 1 (a decay, not growth), "
                             f"got {self.population_decay!r}")
        if not 0 <= self.keep_elites_fraction <= 1:
            raise ValueError(f"ICEMConfig.keep_elites_fraction must lie in [0, 1], got {self.keep_elites_fraction!r}")
        if not 0 <= self.momentum < 1:
            raise ValueError(f"ICEMConfig.momentum must lie in [0, 1) (1 never moves the proposal), "
                             f"got {self.momentum!r}")
        return self

    @property
    def kept_elites(self) -> int:
        """Elites carried into the next iteration (and ``init_elites`` used at iteration 0)."""
        return round(self.keep_elites_fraction * self.elites)

    def population(self, iteration: int) -> int:
        """Candidates scored per request at ``iteration``: the decayed fresh samples plus the kept elites."""
        return max(2 * self.elites, int(self.samples * self.population_decay ** -iteration)) + self.kept_elites

    @property
    def candidates_per_plan(self) -> int:
        return sum(self.population(i) for i in range(self.iterations))


class MPPIConfig(PopulationSettings):
    """Sizes and knobs of one MPPI plan; the sizes match CEMConfig's for budget-matched comparisons."""

    model_config = ConfigDict(json_schema_extra=kind_required)

    kind: Literal["mppi"] = "mppi"
    """Which solver this configures."""
    temperature: float = 1.0
    """Temperature lambda > 0 of the weights exp(-cost / lambda); smaller is greedier."""
    noise_sigma: float = 1.0
    """Standard deviation of the sampling noise in z-scored units (constant over iterations)."""
    keep_mean: bool = True
    """Replace the first sample of every iteration by the current mean."""

    @model_validator(mode="after")
    def _check(self) -> "MPPIConfig":
        check_positive_finite(self, ("temperature",), " (the weights are exp(-cost / temperature))")
        check_positive_finite(self, ("noise_sigma",))
        return self


class GradientConfig(SolverSettings):
    """Sizes and knobs of one gradient plan."""

    model_config = ConfigDict(json_schema_extra=kind_required)

    kind: Literal["gradient"] = "gradient"
    """Which solver this configures."""
    restarts: int = 16
    """Candidates optimised in parallel per request; the cheapest at the end is the plan."""
    steps: int = 30
    """Scoring rounds; an Adam step follows every round but the last (so steps - 1 updates)."""
    lr: float = 0.1
    """Adam learning rate (> 0), in z-scored units per step."""
    var_scale: float = 1.0
    """Standard deviation of the restarts around the initial mean in z-scored units."""

    @model_validator(mode="after")
    def _check(self) -> "GradientConfig":
        check_positive_ints(self, ("restarts", "steps"))
        check_positive_finite(self, ("lr", "var_scale"))
        return self

    @property
    def rounds(self) -> int:
        return self.steps

    @property
    def candidates_per_plan(self) -> int:
        return self.restarts * self.steps


class GoalHeadConfig(SolverSettings):
    """The goal head's control: no planning; the plan is the DA-LeWM goal-action head's block h_goal([z_t, z_g])
    (projected onto the action box), repeated over the horizon and scored once. Run beside a goal-started
    solver on the same episodes, it shows what the head achieves without the search (DA-LeWM and all_heads
    checkpoints only). By default it re-asks the head every block (horizon 1): the head as a policy."""

    model_config = ConfigDict(json_schema_extra=kind_required)

    kind: Literal["goal_head"] = "goal_head"
    """Which solver this configures."""
    horizon: int = 1
    """Blocks of the plan (the head's block repeated); the cost sees the latent after the last."""
    receding_horizon: int = 1
    """Blocks executed before the head is asked again (1: every 5 raw actions)."""
    goal_start: bool = Field(True, exclude=True)
    """Always on: the plan is the goal-action head's block (so left out of dumps, labels and ids)."""

    @model_validator(mode="after")
    def _check(self) -> "GoalHeadConfig":
        if not self.goal_start:
            raise ValueError("GoalHeadConfig.goal_start: the goal-head control plans nothing but the head's block; "
                             "it cannot be turned off")
        return self

    @property
    def rounds(self) -> int:
        return 1

    @property
    def candidates_per_plan(self) -> int:
        return 1
