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

The sampling, scoring, elite selection and plan projection are the sampling kit that iCEM and MPPI
share (``dalewm.planning.solver``); only the refit (mean and unbiased std of the elites) is CEM's own.
NaN and +inf costs both rank last, ties among them by candidate index.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from dalewm.planning.solver import (CostFn, SolverResult, cheapest, check_snapshot_rounds, gaussian_noise,
                                    goal_candidate, projected_plan, request_generators, sample_candidates, score,
                                    start_mean)
from dalewm.planning.solver_configs import CEMConfig

__all__ = ["CEMConfig", "CostFn", "cem"]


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
    generators = request_generators(seeds, "cem")
    device = torch.device(device)
    iters = set(check_snapshot_rounds(snapshot_iters, cfg.iterations))
    r, h = len(seeds), cfg.horizon
    goal = goal_candidate(cfg, goal_block, (r, h, block_dim), device)
    mean = start_mean(init_mean, (r, h, block_dim), device, goal)
    std = torch.full((r, h, block_dim), float(cfg.var_scale), dtype=torch.float32, device=device)
    snapshots: dict[int, tuple[torch.Tensor, torch.Tensor]] = {}
    elites = elite_costs = None
    for it in range(cfg.iterations):
        eps = gaussian_noise(generators, cfg.samples, h, block_dim, device)
        candidates = sample_candidates(mean, std, eps, keep_mean=cfg.keep_mean, goal=goal)
        if project is not None:
            candidates = project(candidates)
        costs = score(cost, candidates)
        if it in iters:
            snapshots[it] = (candidates.clone(), costs.clone())
        elites, elite_costs = cheapest(candidates, costs, cfg.elites)
        mean = elites.mean(dim=1)
        std = elites.std(dim=1)
    return SolverResult(plan=projected_plan(mean, project), elites=elites, elite_costs=elite_costs,
                        snapshots=snapshots)
