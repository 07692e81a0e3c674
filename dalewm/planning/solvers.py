"""The planning solvers, by name: ``kind`` in a solver's configuration picks its function.

``SolverConfig`` is the tagged union of the solvers' configurations (``{kind: icem, noise_beta: 3}``
in a sweep file validates as ``ICEMConfig``), and ``solve(cost, seeds, block_dim, cfg, ...)`` runs the
solver it names. Adding a solver is its own file (a config deriving from ``SolverSettings`` with a
``kind`` literal, and a function with ``dalewm.planning.solver``'s signature) and one line here.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated

from pydantic import Discriminator, Tag

from dalewm.planning.cem import CEMConfig, cem
from dalewm.planning.gradient import GradientConfig, gradient
from dalewm.planning.icem import ICEMConfig, icem
from dalewm.planning.mppi import MPPIConfig, mppi
from dalewm.planning.solver import SolverResult

SOLVERS: dict[str, tuple[type, Callable[..., SolverResult]]] = {
    "cem": (CEMConfig, cem),
    "icem": (ICEMConfig, icem),
    "mppi": (MPPIConfig, mppi),
    "gradient": (GradientConfig, gradient),
}
"""kind -> (its configuration type, its function)."""

def _kind(value) -> str:
    """A configuration's solver: its ``kind``; a mapping without one is the paper's CEM."""
    return value.get("kind", "cem") if isinstance(value, dict) else getattr(value, "kind", "cem")


SolverConfig = Annotated[Annotated[CEMConfig, Tag("cem")] | Annotated[ICEMConfig, Tag("icem")]
                         | Annotated[MPPIConfig, Tag("mppi")] | Annotated[GradientConfig, Tag("gradient")],
                         Discriminator(_kind)]
"""Any solver's configuration; ``kind`` says which (none: cem)."""

DIFFERENTIABLE = frozenset({"gradient"})
"""Solvers that need a differentiable cost (a learned model's, not a simulator's)."""


def solve(cost, seeds, block_dim: int, cfg, **kwargs) -> SolverResult:
    """Run the solver that ``cfg`` configures (``cfg.kind``) with ``dalewm.planning.solver``'s arguments."""
    return SOLVERS[cfg.kind][1](cost, seeds, block_dim, cfg, **kwargs)


def needs_gradient(cfg) -> bool:
    return cfg.kind in DIFFERENTIABLE
