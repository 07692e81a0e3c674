"""Gradient-descent planning in z-scored action-block space: Adam on the actions through a differentiable cost.

A world model is differentiable, so the cost of a candidate can be lowered by following its gradient with
respect to the actions instead of by sampling (Henaff, Whitney & LeCun 2017, "Model-Based Planning with
Discrete and Continuous Actions"; the usual gradient-descent baseline of latent world-model planning).
Each candidate improves at every step instead of being one draw among many, but the descent finds a
local minimum, so several restarts are optimised in parallel and the cheapest wins.

Per request r: ``restarts`` candidates start at the proposal mean + var_scale * eps (eps ~ N(0, I), the
first one the mean itself), as CEM's first samples do; with ``goal_start`` the last restart starts at the
goal plan (``dalewm.planning.solver``), which is also the mean where no warm start gives one. Each of
``steps`` rounds scores the candidates and, except after the last round, takes one ``torch.optim.Adam``
step on the costs summed over requests and restarts (rows are independent, so every candidate gets its
own cost's gradient; non-finite costs contribute none). With ``project`` the candidates are projected
before the first round and after every Adam step (projected gradient descent), so every scored candidate
is executable. The plan is the restart with the lowest cost in the last round, i.e. an actually scored
candidate; the elites are all restarts, cheapest first (NaN costs rank last). Snapshot i holds the
candidates and costs scored in round i, before that round's update.

Batch invariance as in ``cem``: request r draws its noise from its own generator seeded with ``seeds[r]``
(on the CPU, float32) and Adam is elementwise, so a request's plan never depends on its batch.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from dalewm.planning.solver import (CostFn, SolverResult, cheapest, check_cost_shape, check_snapshot_rounds,
                                    gaussian_noise, goal_candidate, ranked, request_generators, sample_candidates,
                                    start_mean)
from dalewm.planning.solver_configs import GradientConfig


def _differentiable_costs(cost: CostFn, candidates: torch.Tensor) -> torch.Tensor:
    costs = cost(candidates)
    check_cost_shape(costs, candidates)
    if not costs.requires_grad:
        raise TypeError("gradient planner needs a differentiable cost: the costs it returned do not require grad "
                        "(a simulator oracle, or a cost computed under torch.no_grad or on detached tensors, "
                        "cannot be planned with gradients; use a sampling solver such as cem)")
    return costs


def gradient(cost: CostFn, seeds: Sequence[int], block_dim: int, cfg: GradientConfig, *,
             snapshot_iters: Sequence[int] = (), device: torch.device | str = "cpu",
             project: Callable[[torch.Tensor], torch.Tensor] | None = None,
             init_mean: torch.Tensor | None = None, goal_block: torch.Tensor | None = None) -> SolverResult:
    """Minimise a differentiable ``cost`` for ``len(seeds)`` requests at once by Adam from ``cfg.restarts`` starts.

    ``init_mean`` (R, H, block_dim) is the mean the restarts start around (None: zeros, or the goal plan of
    a goal start from ``goal_block`` (R, block_dim)). Snapshot rounds
    are 0..steps-1. TypeError when the cost's output does not require grad.
    """
    generators = request_generators(seeds, "gradient")
    device = torch.device(device)
    iters = set(check_snapshot_rounds(snapshot_iters, cfg.steps))
    r, h = len(seeds), cfg.horizon
    goal = goal_candidate(cfg, goal_block, (r, h, block_dim), device)
    mean = start_mean(init_mean, (r, h, block_dim), device, goal)
    eps = gaussian_noise(generators, cfg.restarts, h, block_dim, device)
    start = sample_candidates(mean, float(cfg.var_scale), eps, keep_mean=True, goal=goal)
    if project is not None:
        start = project(start)
    candidates = start.detach().requires_grad_(True)
    optimiser = torch.optim.Adam([candidates], lr=cfg.lr)
    snapshots: dict[int, tuple[torch.Tensor, torch.Tensor]] = {}
    costs = None
    with torch.enable_grad():
        for step in range(cfg.steps):
            if step:
                optimiser.zero_grad(set_to_none=True)
                torch.where(torch.isfinite(costs), costs, 0.0).sum().backward()
                optimiser.step()
                if project is not None:
                    with torch.no_grad():
                        candidates.copy_(project(candidates))
            costs = _differentiable_costs(cost, candidates)
            if step in iters:
                snapshots[step] = (candidates.detach().clone(), ranked(costs))
    final = ranked(costs)
    elites, elite_costs = cheapest(candidates.detach(), final, cfg.restarts)
    return SolverResult(plan=elites[:, 0], elites=elites, elite_costs=elite_costs, snapshots=snapshots)
