"""The auxiliary heads of DA-LeWM and the all-heads ablation: trained beside the predictor; the
goal-action head can also start a planner (``goal_start``, ``dalewm.planning.model_cost.goal_blocks``).

Each head is an MLP with 2 hidden layers (Linear, LayerNorm, GELU) and a linear output. On a clip of
latents z_0..z_3 and z-scored action blocks a_0..a_2 (block k = the 5 raw actions from frame k to k+1):
  inverse  h_inv([z_k, z_{k+1}]) -> a_k,  k = 0, 1, 2
  goal     h_goal([z_k, z_3])    -> a_k,  k = 0, 1, 2 (goal = the clip's final frame, 15/10/5 raw steps ahead)
  reward   h_r([z_k, a_k])       -> r_k,  k = 0, 1, 2 (legacy proxy of the paper's appendix A)
  value    h_v(z_k)              -> V_k,  k = 0..3    (legacy proxy)
Every loss is the mean squared error over its targets.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class HeadMLP(nn.Module):
    def __init__(self, dim_in: int, hidden: int, dim_out: int):
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(dim_in, hidden), nn.LayerNorm(hidden), nn.GELU(),
            nn.Linear(hidden, hidden), nn.LayerNorm(hidden), nn.GELU(),
            nn.Linear(hidden, dim_out),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


def head_inputs(name: str, z: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """The input of head ``name`` for every target of the clip: z (B, F, D), actions (B, F-1, A)."""
    last = z.shape[1] - 1
    if name == "inverse":
        return torch.cat([z[:, :-1], z[:, 1:]], dim=-1)
    if name == "goal":
        return torch.cat([z[:, :-1], z[:, last:].expand(-1, last, -1)], dim=-1)
    if name == "reward":
        return torch.cat([z[:, :-1], actions], dim=-1)
    if name == "value":
        return z
    raise ValueError(f"unknown head {name!r}")


def head_targets(name: str, batch: dict[str, torch.Tensor]) -> torch.Tensor:
    """Targets of head ``name`` from a clip batch: action blocks (B, F-1, A), rewards (B, F-1, 1), values (B, F, 1)."""
    if name in ("inverse", "goal"):
        return batch["actions"]
    if name == "reward":
        return batch["reward"][:, :-1, None]
    if name == "value":
        return batch["value"][:, :, None]
    raise ValueError(f"unknown head {name!r}")


def build_head(name: str, latent_dim: int, block_dim: int, hidden: int) -> HeadMLP:
    dim_in, dim_out = {
        "inverse": (2 * latent_dim, block_dim),
        "goal": (2 * latent_dim, block_dim),
        "reward": (latent_dim + block_dim, 1),
        "value": (latent_dim, 1),
    }[name]
    return HeadMLP(dim_in, hidden, dim_out)


def head_loss(name: str, head: nn.Module, z: torch.Tensor, batch: dict[str, torch.Tensor]) -> torch.Tensor:
    target = head_targets(name, batch)
    prediction = head(head_inputs(name, z, batch["actions"]))
    return F.mse_loss(prediction.float(), target.float())
