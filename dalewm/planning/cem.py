"""Batched cross-entropy method in z-scored action-block space (SPEC section 7, paper appendix A).

One of the solvers of ``dalewm.planning.solvers``, with their conventions (``dalewm.planning.solver``):
it sees only ``cost(candidates (R, S, H, block_dim)) -> (R, S)``, so any world model (or any cost at
all) can be planned with; ``dalewm.planning.model_cost`` builds that cost from a WorldModel.

Per request r and iteration: sample S candidates mean_r + std_r * eps (eps ~ N(0, I)), score them,
keep the E cheapest (the elites) and refit mean_r and std_r to the elites. The proposal starts at
mean 0 and std ``var_scale``. As in stable-worldmodel's CEMSolver (the solver LeWM and the paper
used), the first candidate of every iteration is the current mean itself and std is the unbiased
standard deviation of the elites. The plan is the final mean. With ``goal_start`` the goal plan
(``dalewm.planning.solver``) is the initial mean (unless a warm start gives one) and the last sample of
every iteration.

Executable candidates: with ``project`` (``dalewm.planning.projection.projector``) every sampled
candidate is projected onto the action box before it is scored, and the proposal is refit on the
projected elites; snapshots and elites hold projected candidates and the plan is the projected final
mean. So the cost only ever sees actions that can be executed exactly as scored. Without ``project``
the solver is the plain CEM (any cost at all).

Batch invariance: every request draws its noise from its own ``torch.Generator`` seeded with its
seed (on the CPU, in float32, whatever the device), elites are chosen by a stable sort (ties go to
the lower candidate index) and every step is row-wise, so a request's plan depends only on its
seed and on the costs of its own candidates, never on which other requests share the batch.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from dalewm.planning.solver import CostFn, SolverResult, check_snapshot_rounds, goal_candidate, start_mean
from dalewm.planning.solver_configs import CEMConfig

__all__ = ["CEMConfig", "CostFn", "cem"]


def _noise(generators: list[torch.Generator], shape: tuple[int, ...], device: torch.device) -> torch.Tensor:
    eps = torch.stack([torch.randn(shape, generator=g, dtype=torch.float32) for g in generators])
    return eps.to(device, non_blocking=True)


def cem(cost: CostFn, seeds: Sequence[int], block_dim: int, cfg: CEMConfig, *,
        snapshot_iters: Sequence[int] = (), device: torch.device | str = "cpu",
        project: Callable[[torch.Tensor], torch.Tensor] | None = None,
        init_mean: torch.Tensor | None = None, goal_block: torch.Tensor | None = None) -> SolverResult:
    """Minimise ``cost`` for ``len(seeds)`` requests at once; request r samples from ``seeds[r]``.

    NaN costs rank last (as +inf). Snapshots hold copies of the population of the asked iterations
    (0-based; the cheapest candidates of the last one are the returned elites). ``project`` maps the
    candidates (R, S, H, block_dim) onto the executable set before they are scored (module doc);
    ``init_mean`` (R, H, block_dim) starts the proposal there instead of at 0 (a warm start);
    ``goal_block`` (R, block_dim) is the goal head's block of a goal start (``cfg.goal_start``).
    """
    if len(seeds) == 0:
        raise ValueError("cem needs at least one request")
    device = torch.device(device)
    iters = set(check_snapshot_rounds(snapshot_iters, cfg.iterations))
    r, s, e, h = len(seeds), cfg.samples, cfg.elites, cfg.horizon
    generators = [torch.Generator().manual_seed(int(seed)) for seed in seeds]
    goal = goal_candidate(cfg, goal_block, (r, h, block_dim), device)
    mean = start_mean(init_mean, (r, h, block_dim), device, goal)
    std = torch.full((r, h, block_dim), float(cfg.var_scale), dtype=torch.float32, device=device)
    snapshots: dict[int, tuple[torch.Tensor, torch.Tensor]] = {}
    elites = elite_costs = None
    for it in range(cfg.iterations):
        candidates = mean[:, None] + std[:, None] * _noise(generators, (s, h, block_dim), device)
        if cfg.keep_mean:
            candidates[:, 0] = mean
        if goal is not None:
            candidates[:, -1] = goal
        if project is not None:
            candidates = project(candidates)
        costs = cost(candidates)
        if tuple(costs.shape) != (r, s):
            raise ValueError(f"cost returned shape {tuple(costs.shape)}, expected {(r, s)}")
        costs = torch.nan_to_num(costs.detach(), nan=float("inf"))
        if it in iters:
            snapshots[it] = (candidates.clone(), costs.clone())
        order = torch.sort(costs, dim=1, stable=True).indices[:, :e]
        elites = torch.take_along_dim(candidates, order[:, :, None, None], dim=1)
        elite_costs = torch.take_along_dim(costs, order, dim=1)
        mean = elites.mean(dim=1)
        std = elites.std(dim=1)
    if project is not None:
        mean = project(mean[:, None])[:, 0]
    return SolverResult(plan=mean, elites=elites, elite_costs=elite_costs, snapshots=snapshots)
