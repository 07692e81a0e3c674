"""SIGReg: the sketched Epps-Pulley test of the latents against an isotropic Gaussian (LeJEPA / LeWM).

For latents (T, B, D): draw M = 1024 fresh random unit directions (from the regulariser's own
generator, so the draws are the same for every variant of one training seed), project, and for every
time step and direction evaluate the Epps-Pulley statistic against N(0, 1)

    EP = B * sum_k w_k [ (mean_b cos(t_k h_b) - exp(-t_k^2 / 2))^2 + (mean_b sin(t_k h_b))^2 ]

on 17 knots t_k = 3k/16 with weights w_k = (dt at the two ends, 2 dt inside) x exp(-t_k^2 / 2). The
weights are twice the trapezoid rule on [0, 3], so EP approximates the integral over [-3, 3] of
B |phi_emp(t) - phi_N(t)|^2 exp(-t^2 / 2) dt (the integrand is even). The loss is the mean of EP over
directions and time steps. The statistic is computed in float32 even under autocast.

Data-parallel training (``over_processes``): the batch means of cos and sin are taken over the global
batch, the sums of every process added with an autograd-aware all_reduce and B the global batch, so
the statistic is the one of the concatenated batch (``dalewm.collectives``). Per-process statistics
(LeWM's published code) test B/devices samples each: a weaker test of Gaussianity whose scale changes
with the device count.
Every process draws the same directions (the same seed, one draw per step on each). The all_reduce's
backward sums the processes' gradients, so each process's gradient is ``devices`` times the global
loss's gradient through its shard, and DDP's averaging of parameter gradients gives the global one.
"""

from __future__ import annotations

import torch
from torch import nn

from dalewm.collectives import sum_over_processes, world_size

NUM_DIRECTIONS = 1024
NUM_KNOTS = 17
T_MAX = 3.0


def knots_and_weights(num_knots: int = NUM_KNOTS, t_max: float = T_MAX) -> tuple[torch.Tensor, torch.Tensor]:
    """Knots t_k on [0, t_max] and weights (dt ends, 2 dt inside) x exp(-t_k^2 / 2), float64."""
    t = torch.linspace(0.0, t_max, num_knots, dtype=torch.float64)
    dt = t_max / (num_knots - 1)
    w = torch.full((num_knots,), 2 * dt, dtype=torch.float64)
    w[0] = w[-1] = dt
    return t, w * torch.exp(-t.square() / 2)


def epps_pulley(projections: torch.Tensor, t: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """(..., B, M) projected samples -> (..., M) statistics; samples run along dim -2."""
    b = projections.shape[-2]
    phase = projections.unsqueeze(-1) * t                      # (..., B, M, K)
    cos_err = phase.cos().mean(-3) - torch.exp(-t.square() / 2)
    sin_mean = phase.sin().mean(-3)
    return b * ((cos_err.square() + sin_mean.square()) @ weights)


def epps_pulley_over_processes(projections: torch.Tensor, t: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """``epps_pulley`` of the batches of all processes of the default group taken together (equal shards)."""
    b = projections.shape[-2] * world_size()
    phase = projections.unsqueeze(-1) * t                      # (..., B_local, M, K)
    sums = sum_over_processes(torch.stack([phase.cos().sum(-3), phase.sin().sum(-3)]))
    cos_err = sums[0] / b - torch.exp(-t.square() / 2)
    sin_mean = sums[1] / b
    return b * ((cos_err.square() + sin_mean.square()) @ weights)


class SIGReg(nn.Module):
    """The regulariser; ``forward(z)`` with z of shape (T, B, D) returns the scalar loss."""

    def __init__(self, num_directions: int = NUM_DIRECTIONS, num_knots: int = NUM_KNOTS, t_max: float = T_MAX,
                 seed: int = 0, over_processes: bool = False):
        super().__init__()
        self.num_directions = num_directions
        self.over_processes = bool(over_processes)  # statistic over the global batch of a data-parallel run
        t, w = knots_and_weights(num_knots, t_max)
        self.register_buffer("t", t.float(), persistent=False)
        self.register_buffer("weights", w.float(), persistent=False)
        # Directions are drawn on the CPU so that CPU and GPU runs of one seed see the same ones.
        self.generator = torch.Generator(device="cpu").manual_seed(int(seed))

    def directions(self, dim: int) -> torch.Tensor:
        """(dim, M) fresh unit directions from the regulariser's generator."""
        a = torch.randn(dim, self.num_directions, generator=self.generator)
        return a / a.norm(dim=0, keepdim=True)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        if z.ndim != 3:
            raise ValueError(f"SIGReg takes latents of shape (T, B, D), got {tuple(z.shape)}")
        a = self.directions(z.shape[-1]).to(z.device)
        statistic = epps_pulley_over_processes if self.over_processes else epps_pulley
        with torch.autocast(device_type=z.device.type, enabled=False):
            return statistic(z.float() @ a, self.t, self.weights).mean()

    def state(self) -> torch.Tensor:
        """The generator's state (for a checkpoint; training could resume with the same directions)."""
        return self.generator.get_state()

    def set_state(self, state: torch.Tensor) -> None:
        self.generator.set_state(state)
