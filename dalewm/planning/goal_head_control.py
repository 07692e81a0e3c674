"""The goal head's control as a solver: the plan is the goal-action head's block, with no search.

Why: a goal-started CEM that beats the greedy floor could owe it to the head alone. This "solver" executes
what the head proposes (``GoalHeadConfig``): the goal plan (``dalewm.planning.solver.goal_plan``, the
head's block repeated over the horizon, already projected onto the action box), scored once so that its
latent cost is reported like any plan's. Run on the same episodes and checkpoint as the goal-started
solver (a solver grid), the paired solver table shows what the search adds.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from dalewm.planning.solver import CostFn, SolverResult, check_snapshot_rounds, goal_candidate
from dalewm.planning.solver_configs import GoalHeadConfig


def goal_head_control(cost: CostFn, seeds: Sequence[int], block_dim: int, cfg: GoalHeadConfig, *,
                      snapshot_iters: Sequence[int] = (), device="cpu", project=None, init_mean=None,
                      goal_block: torch.Tensor | None = None) -> SolverResult:
    """The goal plan of every request (R, H, block_dim) and its cost; nothing is sampled (seeds unused)."""
    device = torch.device(device)
    plan = goal_candidate(cfg, goal_block, (len(seeds), cfg.horizon, block_dim), device)  # already projected
    costs = cost(plan[:, None])
    iters = check_snapshot_rounds(snapshot_iters, cfg.rounds)
    return SolverResult(plan=plan, elites=plan[:, None].clone(), elite_costs=costs,
                        snapshots={i: (plan[:, None].clone(), costs.clone()) for i in iters})
