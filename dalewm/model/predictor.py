"""The action-conditioned causal predictor: one token per frame, AdaLN-zero conditioning on actions.

Token k is the latent z_k plus a learned position embedding; it is conditioned on action block k (the
5 raw actions from frame k to k + 1) through AdaLN-zero (shift, scale and gate for attention and MLP,
regressed from the encoded action and zero-initialised, so every block starts as the identity).
Attention is causal, so output k depends on z_0..z_k and a_0..a_k and predicts z_{k+1}.
"""

from __future__ import annotations

import torch
from torch import nn

from dalewm.model.attention import SelfAttention


class ActionEncoder(nn.Module):
    """(..., block_dim) z-scored action blocks -> (..., dim) conditioning vectors."""

    def __init__(self, block_dim: int, hidden: int, dim: int):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(block_dim, hidden), nn.SiLU(), nn.Linear(hidden, dim))

    def forward(self, a: torch.Tensor) -> torch.Tensor:
        return self.net(a)


def _modulate(x: torch.Tensor, shift: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    return x * (1 + scale) + shift


class AdaLNZeroBlock(nn.Module):
    """Causal transformer block whose LayerNorms are modulated and whose residuals are gated by c."""

    def __init__(self, dim: int, heads: int, head_dim: int, mlp: int, dropout: float):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, elementwise_affine=False, eps=1e-6)
        self.attn = SelfAttention(dim, heads, head_dim, causal=True, qkv_bias=False, dropout=dropout)
        self.norm2 = nn.LayerNorm(dim, elementwise_affine=False, eps=1e-6)
        self.mlp = nn.Sequential(nn.Linear(dim, mlp), nn.GELU(), nn.Dropout(dropout), nn.Linear(mlp, dim),
                                 nn.Dropout(dropout))
        self.modulation = nn.Sequential(nn.SiLU(), nn.Linear(dim, 6 * dim))
        nn.init.zeros_(self.modulation[-1].weight)
        nn.init.zeros_(self.modulation[-1].bias)

    def forward(self, x: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        return self.decode(x, self.modulation(c))[0]

    def decode(self, x: torch.Tensor, mod: torch.Tensor, past: tuple[torch.Tensor, torch.Tensor] | None = None,
               last_only: bool = False) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        """The block on tokens x (N, T, dim) given their modulation (N, T, 6 dim), as ``forward``, with
        the attention's cached keys (``past``) and ``last_only`` of ``SelfAttention.attend``."""
        shift_a, scale_a, gate_a, shift_m, scale_m, gate_m = mod.chunk(6, dim=-1)
        y, kv = self.attn.attend(_modulate(self.norm1(x), shift_a, scale_a), past, last_only)
        if last_only:
            x, gate_a, shift_m, scale_m, gate_m = (v[:, -1:] for v in (x, gate_a, shift_m, scale_m, gate_m))
        x = x + gate_a * y
        return x + gate_m * self.mlp(_modulate(self.norm2(x), shift_m, scale_m)), kv


class Predictor(nn.Module):
    """(N, T, dim) latents and (N, T, dim) action embeddings -> (N, T, dim) features; T <= history."""

    def __init__(self, dim: int, depth: int, heads: int, head_dim: int, mlp: int, dropout: float, history: int):
        super().__init__()
        self.history = history
        self.pos_embed = nn.Parameter(torch.zeros(1, history, dim))
        nn.init.trunc_normal_(self.pos_embed, std=0.02)
        self.blocks = nn.ModuleList([AdaLNZeroBlock(dim, heads, head_dim, mlp, dropout) for _ in range(depth)])
        self.norm = nn.LayerNorm(dim)

    def forward(self, z: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        t = z.shape[1]
        if not 1 <= t <= self.history or c.shape[:2] != z.shape[:2]:
            raise ValueError(f"predictor takes 1..{self.history} frames with one action each, "
                             f"got latents {tuple(z.shape)} and actions {tuple(c.shape)}")
        x = z + self.pos_embed[:, :t]
        for block in self.blocks:
            x = block(x, c)
        return self.norm(x)

    def modulations(self, c: torch.Tensor) -> list[torch.Tensor]:
        """Every block's AdaLN modulation (N, H, 6 dim) of action embeddings c (N, H, dim).

        They depend on the actions only, so a rollout computes them once for all its blocks instead
        of once per window position per step.
        """
        return [block.modulation(c) for block in self.blocks]

    def extend(self, z: torch.Tensor, mods: list[torch.Tensor], cache: list | None) -> tuple[torch.Tensor, list]:
        """Append one token (latent z (N, dim)) to a window that starts at position 0 and has not slid yet.

        Causal attention leaves the earlier tokens' features unchanged, so only the new token goes
        through the blocks, reading the earlier tokens' cached keys and values; ``mods`` are the new
        token's modulations (N, 1, 6 dim) per block. Returns its final features (N, dim), as
        ``forward(window)[:, -1]``, and the grown cache.
        """
        t = 0 if cache is None else cache[0][0].shape[2]
        if t >= self.history:
            raise ValueError(f"the window holds at most {self.history} tokens")
        x = (z + self.pos_embed[0, t])[:, None]
        grown = []
        for i, block in enumerate(self.blocks):
            x, kv = block.decode(x, mods[i], None if cache is None else cache[i])
            grown.append(kv)
        return self.norm(x[:, 0]), grown

    def last(self, z: torch.Tensor, mods: list[torch.Tensor]) -> torch.Tensor:
        """``forward(z, c)[:, -1]`` from the window's modulations (N, T, 6 dim) per block, skipping
        the work of the last block that only earlier outputs need."""
        t = z.shape[1]
        x = z + self.pos_embed[:, :t]
        for i, block in enumerate(self.blocks):
            x, _ = block.decode(x, mods[i], last_only=i == len(self.blocks) - 1)
        return self.norm(x[:, -1])
