"""Tiny world models of any variant for planning tests (the shared conftest builds LeWM only)."""

from __future__ import annotations

import torch


def tiny_model(variant: str, seed: int = 0):
    """The tiny ``variant`` with perturbed weights, as a planner world model: an untrained AdaLN-zero
    predictor ignores its actions, so perturbing the weights makes plans depend on them (and gives the
    goal-action head of a dalewm or all_heads model outputs that reach beyond the action box)."""
    from dalewm.model.config import PRESETS
    from dalewm.model.objective import VARIANTS
    from dalewm.model.latent_world_model import LatentWorldModel
    from dalewm.model.world_model import LeWorldModel

    module = LeWorldModel(PRESETS["tiny"], 2, VARIANTS[variant], seed=seed)
    gen = torch.Generator().manual_seed(seed + 100)
    with torch.no_grad():
        for p in module.parameters():
            p.add_(0.3 * torch.randn(p.shape, generator=gen))
    return LatentWorldModel(module)
