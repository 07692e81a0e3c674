"""Plan a batch of requests with one world model: encode, one batched solve, elite latents.

``plan_requests`` is the one code path behind every plan: the model server calls it on the batches
it gathers, and ``LocalPlanner`` calls it in-process (tests, the local MPC runner, benchmarks).
Each request's candidates are projected onto its action box (the request's normalizer) before the
model scores them, so snapshots, elites, elite latents and the plan all belong to executable actions.
A goal-head start (``SolverSettings.goal_start``) takes its block from the model's goal-action head
(``model_cost.goal_blocks``), projected onto the request's box like every candidate, so the initial
mean and the injected candidate are executable blocks too.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from dalewm.observations import Observations
from dalewm.planning.model_cost import (
    context_grouped,
    default_requests_per_call,
    encode_grouped,
    final_latents,
    goal_blocks,
    goal_cost,
)
from dalewm.planning.projection import projector
from dalewm.planning.protocol import WorldModel
from dalewm.planning.requests import PlanRequest, PlanResult
from dalewm.planning.solver import check_snapshot_rounds, goal_plan
from dalewm.planning.solvers import SolverConfig, needs_gradient, solve


def plan_requests(model: WorldModel, requests: Sequence[PlanRequest], *,
                  requests_per_call: int | None | str = "auto") -> list[PlanResult]:
    """Plan all ``requests`` (which must share one solver configuration) in one batched solve.

    ``requests_per_call``: how many requests go through the model per call ("auto": 1 for a learned
    model on a CPU, which makes each plan bit-identical whatever batch it is in; all of them on an
    accelerator, and for the oracle, whose rows never interact). Requests with carried elites of one
    shape and those without are solved apart (an iCEM population holds one number of carried elites
    per solve); a plan never depends on its batch, so the split changes no plan.
    """
    if not requests:
        return []
    cfg: SolverConfig = requests[0].solver
    if any(req.solver != cfg for req in requests):
        raise ValueError("plan_requests: requests in one batch must share one solver configuration")
    bad = [req.normalizer.block_dim for req in requests if req.normalizer.block_dim != model.block_dim]
    if bad:
        raise ValueError(f"plan_requests: a request decodes {bad[0]}-D action blocks, the model takes {model.block_dim}")
    per_call = default_requests_per_call(model) if requests_per_call == "auto" else requests_per_call
    parts: dict[tuple[int, ...] | None, list[int]] = {}
    for i, req in enumerate(requests):
        parts.setdefault(None if req.init_elites is None else req.init_elites.shape, []).append(i)
    out: list[PlanResult | None] = [None] * len(requests)
    for idx in parts.values():
        for i, res in zip(idx, _plan_batch(model, [requests[i] for i in idx], cfg, per_call)):
            out[i] = res
    return out  # type: ignore[return-value]


def _plan_batch(model: WorldModel, requests: Sequence[PlanRequest], cfg: SolverConfig,
                per_call: int | None) -> list[PlanResult]:
    """One batched solve of requests that share ``cfg`` and the shape of their carried elites."""
    iters = check_snapshot_rounds(sorted({i for req in requests for i in req.snapshot_iters}), cfg.rounds)
    # a gradient solver differentiates the model's cost; the others need no autograd at all
    with torch.inference_mode(not needs_gradient(cfg)), torch.no_grad():
        starts = Observations.concat([req.start for req in requests])
        goals = Observations.concat([req.goal for req in requests])
        context = context_grouped(model, starts, per_call)
        goal = encode_grouped(model, goals, per_call)
        project = projector([req.normalizer for req in requests], model.device)
        extra = {}
        goal_block = None
        if cfg.goal_start:  # h_goal([z_t, z_g]) from the start and goal latents, projected onto the box
            head = goal_blocks(model, encode_grouped(model, starts, per_call), goal, per_call)
            goal_block = project(head[:, None, None, :])[:, 0, 0]
            extra["goal_block"] = goal_block
        if requests[0].init_elites is not None:  # the part shares one shape (plan_requests)
            extra["init_elites"] = torch.from_numpy(np.stack([req.init_elites for req in requests])).to(model.device)
        init_mean = None
        if any(req.init_mean is not None for req in requests):
            # requests without a warm start start where the solver would start them alone
            init_mean = (goal_plan(goal_block.cpu(), cfg.horizon) if goal_block is not None
                         else torch.zeros(len(requests), cfg.horizon, model.block_dim, dtype=torch.float32))
            for i, req in enumerate(requests):
                if req.init_mean is not None:
                    init_mean[i] = torch.from_numpy(req.init_mean)
            init_mean = init_mean.to(model.device)
        out = solve(goal_cost(model, context, goal, per_call), [req.seed for req in requests], model.block_dim, cfg,
                    snapshot_iters=iters, device=model.device, project=project, init_mean=init_mean, **extra)
        elite_latents = final_latents(model, context, out.elites, per_call)
        plan = out.plan.cpu().numpy()
        elites = out.elites.cpu().numpy()
        elite_costs = out.elite_costs.double().cpu().numpy()
        elite_latents = elite_latents.double().cpu().numpy()
        snaps = {it: (cands.cpu().numpy(), costs.double().cpu().numpy())
                 for it, (cands, costs) in out.snapshots.items()}
    return [
        PlanResult(plan=plan[i].copy(), elites=elites[i].copy(), elite_costs=elite_costs[i].copy(),
                   elite_latents=elite_latents[i].copy(),
                   snapshots={it: (snaps[it][0][i].copy(), snaps[it][1][i].copy()) for it in req.snapshot_iters})
        for i, req in enumerate(requests)
    ]


def plan_mixed(model: WorldModel, requests: Sequence[PlanRequest], *,
               requests_per_call: int | None | str = "auto") -> list[PlanResult]:
    """``plan_requests`` for requests with possibly different solver configurations (one solve per config)."""
    out: list[PlanResult | None] = [None] * len(requests)
    groups: dict[SolverConfig, list[int]] = {}
    for i, req in enumerate(requests):
        groups.setdefault(req.solver, []).append(i)
    for idx in groups.values():
        for i, res in zip(idx, plan_requests(model, [requests[i] for i in idx], requests_per_call=requests_per_call)):
            out[i] = res
    return out  # type: ignore[return-value]


class LocalPlanner:
    """The in-process planner: ``planner(requests) -> results`` with ``model`` (no server, no Ray)."""

    def __init__(self, model: WorldModel, requests_per_call: int | None | str = "auto"):
        self.model = model
        self.requests_per_call = requests_per_call
        self.batch_sizes: list[int] = []

    def __call__(self, requests: Sequence[PlanRequest]) -> list[PlanResult]:
        self.batch_sizes.append(len(requests))
        return plan_mixed(self.model, requests, requests_per_call=self.requests_per_call)

