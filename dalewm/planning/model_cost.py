"""The planning cost of a world model, evaluated in groups of requests (batch invariance).

A learned model's numbers for one request depend, in the last bits, on how many other rows share the
same matrix multiply (BLAS picks kernels and blockings by shape). Evaluating the model on a fixed
number of requests per call removes that: with ``requests_per_call=1`` every request's rows go
through calls of identical shape and content whatever batch it arrived in, so its costs, hence its
plan, are bit-identical. On a CPU that costs nothing: one request is already up to S x history rows
(900 for S = 300), where this machine's matmuls run at their peak rate, and in bench/bench_planner.py
one request per call planned as fast as or faster than one call for 20-50 requests (whose larger
activations fall out of cache). On a GPU one call for all requests is what fills the device; results
are then reproducible for a fixed batch only.

``goal_blocks`` is the goal-head start's guess (``SolverSettings.goal_start``): the DA-LeWM goal-action
head h_goal([z_t, z_g]), evaluated in the same groups so that it is batch-invariant too.
"""

from __future__ import annotations

import torch

from dalewm.observations import Observations
from dalewm.planning.cem import CostFn
from dalewm.planning.protocol import WorldModel, latent_goal_cost


def default_requests_per_call(model: WorldModel) -> int | None:
    """1 (exact batch invariance) for a model on a CPU; None (all requests in one call) on an
    accelerator or for a model whose rows never interact (``batch_invariant = True``: the oracle)."""
    if getattr(model, "batch_invariant", False):
        return None
    return 1 if torch.device(model.device).type == "cpu" else None


def _groups(n: int, per_call: int | None) -> list[slice]:
    step = n if per_call is None else max(1, int(per_call))
    return [slice(i, min(n, i + step)) for i in range(0, n, step)] if n else []


def encode_grouped(model: WorldModel, obs: Observations, per_call: int | None) -> torch.Tensor:
    """``model.encode(obs)`` in groups of ``per_call`` rows."""
    return torch.cat([model.encode(obs.take(g)) for g in _groups(len(obs), per_call)])


def context_grouped(model: WorldModel, obs: Observations, per_call: int | None) -> torch.Tensor:
    """``model.context(obs)`` in groups of ``per_call`` rows."""
    return torch.cat([model.context(obs.take(g)) for g in _groups(len(obs), per_call)])


def final_latents(model: WorldModel, context: torch.Tensor, candidates: torch.Tensor,
                  per_call: int | None = None) -> torch.Tensor:
    """Predicted latent after the last block, (R, S, D), for candidates (R, S, H, block_dim)."""
    candidates = candidates.to(model.device)
    parts = [model.rollout(context[g], candidates[g])[:, :, -1, :] for g in _groups(candidates.shape[0], per_call)]
    return torch.cat(parts)


def goal_cost(model: WorldModel, context: torch.Tensor, goal: torch.Tensor,
              per_call: int | None = None) -> CostFn:
    """cost(candidates) = squared L2 from the predicted final latent to ``goal`` (R, D), per request."""
    goal = goal.to(model.device)

    def cost(candidates: torch.Tensor) -> torch.Tensor:
        candidates = candidates.to(model.device)
        parts = [latent_goal_cost(model.rollout(context[g], candidates[g]), goal[g], model)
                 for g in _groups(candidates.shape[0], per_call)]
        return torch.cat(parts)

    return cost


GOAL_HEAD = "goal"
"""The goal-action head's name among a trained model's heads (``dalewm.model.config.HEAD_NAMES``)."""


def goal_head(model: WorldModel) -> torch.nn.Module | None:
    """The goal-action head h_goal of a learned model trained with one (``dalewm`` and ``all_heads``), else None
    (LeWM and the other variants, the oracle, any model that is not a ``LatentWorldModel``): the planner's
    ``LatentWorldModel`` holds the trained module as ``model.model``, whose ``heads`` are its variant's."""
    heads = getattr(getattr(model, "model", None), "heads", None)
    if not isinstance(heads, torch.nn.ModuleDict) or GOAL_HEAD not in heads:
        return None
    return heads[GOAL_HEAD]


def goal_blocks(model: WorldModel, start: torch.Tensor, goal: torch.Tensor, per_call: int | None) -> torch.Tensor:
    """(R, block_dim) float32: h_goal([z_t, z_g]) for start and goal latents (R, D), in groups of ``per_call``.

    The head was trained on the z-scored action blocks of ``ClipDataset`` (the checkpoint's action statistics,
    5 raw actions per block, raw dimension fastest), which is exactly the planner's block space, so its
    output needs no rescaling; it is not bounded, so the planner still projects it onto the action box.
    ValueError for a model without a goal head.
    """
    head = goal_head(model)
    if head is None:
        raise ValueError(f"goal_start needs a goal-action head (a dalewm or all_heads checkpoint); this "
                         f"{type(model).__name__} has none")
    start, goal = start.to(model.device), goal.to(model.device)
    with torch.no_grad():
        return torch.cat([head(torch.cat([start[g], goal[g]], dim=-1)).float()
                          for g in _groups(start.shape[0], per_call)])
