"""The planner's view of a trained LeWM / DA-LeWM: the WorldModel protocol of dalewm.planning.protocol.

``context(obs)`` is the latent of the current frame (R, D); ``rollout`` expands it over the S candidates
of each request and rolls all R x S rows through the predictor at once (in row chunks of at most
``max_rows`` to bound memory). Everything runs in eval mode (no dropout, BatchNorm running statistics)
in float32, without gradients, except that ``rollout`` of candidates that require grad (the gradient
solver's) is differentiable in the candidates; the weights are frozen either way.
"""

from __future__ import annotations

import contextlib

import numpy as np
import torch

from dalewm.model.world_model import LeWorldModel
from dalewm.observations import Observations


class LatentWorldModel:
    def __init__(self, model: LeWorldModel, device: torch.device | str = "cpu", *, max_rows: int = 16384,
                 encode_batch: int = 256):
        self.model = model.to(device).eval().requires_grad_(False)  # planning never trains the weights
        self.device = torch.device(device)
        self.latent_dim = model.latent_dim
        self.block_dim = model.block_dim
        self.resolution = model.cfg.resolution
        self.max_rows, self.encode_batch = int(max_rows), int(encode_batch)

    @torch.no_grad()
    def encode(self, obs: Observations) -> torch.Tensor:
        """(B, latent_dim) float32 latents of the observations' frames."""
        pixels = obs.pixels if isinstance(obs, Observations) else np.asarray(obs)
        if pixels.shape[1:3] != (self.resolution, self.resolution):
            raise ValueError(f"this model encodes {self.resolution}x{self.resolution} frames, got {pixels.shape[1:3]}")
        # np.array copies: frames arriving through Ray are read-only, which torch.from_numpy warns about
        parts = [self.model.encode_pixels(torch.from_numpy(np.array(pixels[i:i + self.encode_batch])))
                 for i in range(0, len(pixels), self.encode_batch)]
        return torch.cat(parts) if parts else torch.zeros(0, self.latent_dim, device=self.device)

    def context(self, obs: Observations) -> torch.Tensor:
        """Start contexts: the current frame's latent, (R, latent_dim)."""
        return self.encode(obs)

    def rollout(self, context: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Start latents (R, D) and candidates (R, S, H, block_dim) -> predicted latents (R, S, H, D);
        differentiable in ``actions`` when they require grad."""
        grad = isinstance(actions, torch.Tensor) and actions.requires_grad and torch.is_grad_enabled()
        with contextlib.nullcontext() if grad else torch.no_grad():
            return self._rollout(context, actions)

    def _rollout(self, context: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        actions = torch.as_tensor(actions, dtype=torch.float32, device=self.device)
        context = torch.as_tensor(context, dtype=torch.float32, device=self.device)
        if actions.ndim != 4 or actions.shape[-1] != self.block_dim:
            raise ValueError(f"actions must be (R, S, H, {self.block_dim}), got {tuple(actions.shape)}")
        if context.shape != (actions.shape[0], self.latent_dim):
            raise ValueError(f"context must be (R, {self.latent_dim}) with R = {actions.shape[0]}, "
                             f"got {tuple(context.shape)}")
        r, s, h, a = actions.shape
        z0 = context[:, None, :].expand(r, s, self.latent_dim).reshape(r * s, self.latent_dim)
        flat = actions.reshape(r * s, h, a)
        out = [self.model.rollout(z0[i:i + self.max_rows], flat[i:i + self.max_rows])
               for i in range(0, r * s, self.max_rows)]
        return torch.cat(out).reshape(r, s, h, self.latent_dim)
