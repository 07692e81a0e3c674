"""Model predictive path integral control (MPPI) in z-scored action-block space.

Williams et al. 2016/2017, "Aggressive Driving with Model Predictive Path Integral Control" (ICRA) and
"Information Theoretic MPC for Model-Based Reinforcement Learning" (ICRA): instead of refitting the
proposal to a hard elite set as CEM does, MPPI moves the mean to the average of all samples weighted by
exp(-cost / temperature), a soft-min that uses every scored candidate and tends to the single cheapest
sample as the temperature goes to 0 (refused here: the temperature must be positive).

Per request r and iteration: sample S candidates mean_r + noise_sigma * eps (eps ~ N(0, I)), the first
one the mean itself (``keep_mean``); score them; weights = softmax(-(costs - min cost) / temperature)
over the samples (subtracting the minimum only keeps the exponentials finite), where non-finite costs
(NaN, inf) get weight 0 and a request with no finite cost keeps its mean; mean = sum of weights times
candidates. The std stays ``noise_sigma`` throughout, as in classic MPPI (the sampling noise is the
control noise, not a fitted quantity). The plan is the final mean. ``elites`` only sizes the returned
cheapest candidates of the last iteration (diagnostics); it plays no part in the update. With
``goal_start`` the goal plan (``dalewm.planning.solver``) is the initial mean (unless a warm start gives
one) and the last sample of every iteration.

The conventions are ``cem``'s: NaN costs rank last among the returned elites, every candidate is
projected before it is scored when ``project`` is given (the mean is then a weighted average of
projected candidates, and the plan is projected), and request r draws its noise from its own generator
seeded with ``seeds[r]`` (on the CPU, float32) with row-wise steps and stable sorts, so a request's plan
never depends on the other requests of its batch.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import torch
from dalewm.planning.solver import (CostFn, SolverResult, cheapest, check_snapshot_rounds, gaussian_noise,
                                    goal_candidate, projected_plan, request_generators, sample_candidates, score,
                                    start_mean)
from dalewm.planning.solver_configs import MPPIConfig


def mppi(cost: CostFn, seeds: Sequence[int], block_dim: int, cfg: MPPIConfig, *,
         snapshot_iters: Sequence[int] = (), device: torch.device | str = "cpu",
         project: Callable[[torch.Tensor], torch.Tensor] | None = None,
         init_mean: torch.Tensor | None = None, goal_block: torch.Tensor | None = None) -> SolverResult:
    """Minimise ``cost`` for ``len(seeds)`` requests at once with MPPI; request r samples from ``seeds[r]``.

    ``init_mean`` (R, H, block_dim) is the initial mean (None: zeros, or the goal plan of a goal start
    from ``goal_block`` (R, block_dim)). The plan is the final weighted mean;
    elites are the ``cfg.elites`` cheapest candidates of the last iteration; snapshots hold copies of the
    populations of the asked iterations (0-based).
    """
    generators = request_generators(seeds, "mppi")
    device = torch.device(device)
    iters = set(check_snapshot_rounds(snapshot_iters, cfg.iterations))
    r, h = len(seeds), cfg.horizon
    goal = goal_candidate(cfg, goal_block, (r, h, block_dim), device)
    mean = start_mean(init_mean, (r, h, block_dim), device, goal)
    snapshots: dict[int, tuple[torch.Tensor, torch.Tensor]] = {}
    candidates = costs = None
    for it in range(cfg.iterations):
        eps = gaussian_noise(generators, cfg.samples, h, block_dim, device)
        candidates = sample_candidates(mean, cfg.noise_sigma, eps, keep_mean=cfg.keep_mean, goal=goal)
        if project is not None:
            candidates = project(candidates)
        costs = score(cost, candidates)
        if it in iters:
            snapshots[it] = (candidates.clone(), costs.clone())
        finite = torch.isfinite(costs)
        least = torch.where(finite, costs, math.inf).amin(dim=1, keepdim=True)
        weights = torch.softmax(torch.where(finite, -(costs - least) / cfg.temperature, -math.inf), dim=1)
        weighted = (weights[:, :, None, None] * candidates).sum(dim=1)
        mean = torch.where(finite.any(dim=1)[:, None, None], weighted, mean)
    elites, elite_costs = cheapest(candidates, costs, cfg.elites)
    return SolverResult(plan=projected_plan(mean, project), elites=elites, elite_costs=elite_costs, snapshots=snapshots)
