"""What the planner and the diagnostics see of a world model: ``encode``, ``context`` and ``rollout``.

A model may also say ``differentiable = False`` (the oracle, a simulator): the gradient solver then
refuses it. Candidates live in z-scored action-block space: a candidate is (H, block_dim) with block_dim =
frameskip (5) x raw action dim, z-scored with the training split's action statistics. A learned model
consumes them directly; the oracle turns them back into raw actions with its ActionNormalizer.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol, runtime_checkable

import torch

if TYPE_CHECKING:  # annotations only: Observations is imported from dalewm.observations, not from here
    from dalewm.observations import Observations


@runtime_checkable
class WorldModel(Protocol):
    latent_dim: int
    block_dim: int      # dimension of one action block (frameskip x raw action dim)
    device: torch.device

    def encode(self, obs: Observations) -> torch.Tensor:
        """(B, latent_dim) float32 latents: goal latents, probe inputs, displacement diagnostics."""

    def context(self, obs: Observations) -> torch.Tensor:
        """(R, ...) start contexts for ``rollout``, one per start observation; rows concatenate."""

    def rollout(self, context: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Predicted latents after each block: actions (R, S, H, block_dim) -> (R, S, H, latent_dim)."""


def latent_goal_cost(predicted: torch.Tensor, goal: torch.Tensor, model=None) -> torch.Tensor:
    """The planning cost of the last predicted latent (R, S, H, D) against the goal (R, D): squared L2,
    unless ``model`` defines its own ``latent_cost(final (R, S, D), goal (R, 1, D)) -> (R, S)`` (the
    oracle on PushT, whose latent cost is the squared pose cost). Either way it is a squared distance,
    so the margin diagnostic's sqrt of it is the model's distance."""
    final = predicted[:, :, -1, :]
    custom = getattr(model, "latent_cost", None)
    if custom is not None:
        return custom(final, goal[:, None, :])
    return ((final - goal[:, None, :]) ** 2).sum(-1)
