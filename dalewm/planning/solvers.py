"""The planning solvers, by name: ``kind`` in a solver's configuration picks its function.

``SolverConfig`` is the tagged union of the solvers' configurations (``dalewm.planning.solver_configs``,
re-exported here; ``{kind: icem, noise_beta: 3}`` in a sweep file validates as ``ICEMConfig``), and
``solve(cost, seeds, block_dim, cfg, ...)`` runs the solver it names. Adding a solver is its config in
``solver_configs`` (deriving from ``SolverSettings`` with a ``kind`` literal, and a member of
``SolverConfig``), its function in its own file with ``dalewm.planning.solver``'s signature, and one line
here.
"""

from __future__ import annotations

from collections.abc import Callable

from dalewm.planning.cem import CEMConfig, cem
from dalewm.planning.goal_head_control import goal_head_control
from dalewm.planning.gradient import GradientConfig, gradient
from dalewm.planning.icem import ICEMConfig, icem
from dalewm.planning.mppi import MPPIConfig, mppi
from dalewm.planning.solver import SolverResult
from dalewm.planning.solver_configs import (DIFFERENTIABLE, GoalHeadConfig, SolverConfig,  # noqa: F401  (re-exported)
                                            needs_gradient)

SOLVERS: dict[str, tuple[type, Callable[..., SolverResult]]] = {
    "cem": (CEMConfig, cem),
    "icem": (ICEMConfig, icem),
    "mppi": (MPPIConfig, mppi),
    "gradient": (GradientConfig, gradient),
    "goal_head": (GoalHeadConfig, goal_head_control),
}
"""kind -> (its configuration type, its function)."""


def solve(cost, seeds, block_dim: int, cfg, **kwargs) -> SolverResult:
    """Run the solver that ``cfg`` configures (``cfg.kind``) with ``dalewm.planning.solver``'s arguments."""
    return SOLVERS[cfg.kind][1](cost, seeds, block_dim, cfg, **kwargs)


