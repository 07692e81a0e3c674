"""The planning solvers, by name: the one registry from a solver's ``kind`` to its configuration type and
its function, which evaluation, the diagnostics, the sweep schema and the CLI all read.

``SOLVERS[kind]`` is a ``Solver``: its config (``dalewm.planning.solver_configs``), its function (named by
its import path and imported on first use, so sweep files, job records and ``--help`` read the registry
without torch) and what it needs (a differentiable cost). What kinds of solver there are derives from it:
``SolverConfig`` is the tagged union of every registered config (``{kind: icem, noise_beta: 3}`` in a sweep
file validates as ``ICEMConfig``; a mapping without ``kind`` is the paper's CEM), ``SamplingSolverConfig``
that of the sampling solvers (those whose config is a ``PopulationSettings``: every round scores a
population, what the CEM-stage diagnostics rank), and ``solve(cost, seeds, block_dim, cfg, ...)`` runs the
solver ``cfg.kind`` names. Adding a solver is its config in ``solver_configs`` (deriving from
``SolverSettings`` with a ``kind`` literal), its function in its own file with ``dalewm.planning.solver``'s
signature, and one line here.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated, Union

from pydantic import Discriminator, Tag

from dalewm.planning.solver_configs import (CEMConfig, GoalHeadConfig, GradientConfig, ICEMConfig, MPPIConfig,
                                            PopulationSettings, SolverSettings)


@dataclass(frozen=True)
class Solver:
    """A registered solver: its configuration type, where its function lives, and what it needs."""

    config: type[SolverSettings]
    function_path: str
    """``module.function``, imported when the solver first runs (the configs stay importable without torch)."""
    differentiable: bool = False
    """Needs a differentiable cost (a learned model's, not a simulator's)."""

    @property
    def sampling(self) -> bool:
        """Whether every round scores a population of candidates (what cem_stage ranks)."""
        return issubclass(self.config, PopulationSettings)

    @property
    def function(self) -> Callable:
        module, name = self.function_path.rsplit(".", 1)
        return getattr(importlib.import_module(module), name)


SOLVERS: dict[str, Solver] = {
    "cem": Solver(CEMConfig, "dalewm.planning.cem.cem"),
    "icem": Solver(ICEMConfig, "dalewm.planning.icem.icem"),
    "mppi": Solver(MPPIConfig, "dalewm.planning.mppi.mppi"),
    "gradient": Solver(GradientConfig, "dalewm.planning.gradient.gradient", differentiable=True),
    "goal_head": Solver(GoalHeadConfig, "dalewm.planning.goal_head_control.goal_head_control"),
}
"""kind -> the solver (its ``kind`` literal is the key)."""


def configs(*, sampling: bool = False) -> dict[str, type[SolverSettings]]:
    """kind -> configuration type of every registered solver (with ``sampling``: of the sampling ones)."""
    return {kind: s.config for kind, s in SOLVERS.items() if s.sampling or not sampling}


def _kind(value) -> str:
    """A configuration's solver: its ``kind``; a mapping without one is the paper's CEM."""
    return value.get("kind", "cem") if isinstance(value, dict) else getattr(value, "kind", "cem")


def _union(kinds: dict[str, type]):
    return Annotated[Union[tuple(Annotated[config, Tag(kind)] for kind, config in kinds.items())],
                     Discriminator(_kind)]


SolverConfig = _union(configs())
"""Any solver's configuration; ``kind`` says which (none: cem)."""

SamplingSolverConfig = _union(configs(sampling=True))
"""A sampling solver's configuration (cem, icem, mppi); ``kind`` says which (none: cem)."""


def is_sampling(cfg) -> bool:
    """Whether the solver ``cfg`` configures scores a population every round."""
    return SOLVERS[cfg.kind].sampling


def needs_gradient(cfg) -> bool:
    """Whether the solver ``cfg`` configures needs a differentiable cost."""
    return SOLVERS[cfg.kind].differentiable


def solve(cost, seeds, block_dim: int, cfg, **kwargs):
    """Run the solver that ``cfg`` configures (``cfg.kind``) with ``dalewm.planning.solver``'s arguments;
    returns its ``SolverResult``."""
    return SOLVERS[cfg.kind].function(cost, seeds, block_dim, cfg, **kwargs)
