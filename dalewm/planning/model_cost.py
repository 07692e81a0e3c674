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
