"""The ViT encoder (pre-norm blocks, CLS token, learned position embedding), in plain torch.

``paper``: ViT-Tiny/14 at 224 px (width 192, 12 layers, 3 heads, MLP 4x). The CLS token after the
final LayerNorm is the image feature that the projector maps to the latent z.

Position embedding start (``pos_init``): ``trunc_normal`` (std 0.02, LeWM's ViT) or ``sincos`` (a 2-D
sine-cosine table as in MAE / I-JEPA, still learned afterwards). Why it matters: a patch token sees
only its own 8 x 8 pixels, so the global position of a small object (TwoRoom's agent is a 4-pixel dot
at 64 px) reaches the CLS token only through the position embedding. Started at std 0.02, that signal
is 30 times weaker than the patch content (RMS per channel 0.020 against 0.60 on a TwoRoom frame), and a LeWM trained 750 steps on TwoRoom encoded the
agent's offset inside its patch instead: moving the agent by exactly one patch returned the latent to
within 38% of where it started, a half-patch move was the farthest. A full-strength start gives the
encoder the global position from step 0.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from dalewm.model.attention import SelfAttention


POS_INITS = ("trunc_normal", "sincos")


def sincos_2d(grid: int, width: int) -> torch.Tensor:
    """(grid * grid, width) 2-D sine-cosine position table (MAE's): half the channels encode the row,
    half the column, each as sin / cos pairs at geometric frequencies; the CLS position stays 0."""
    if width % 4:
        raise ValueError(f"a 2-D sine-cosine table needs a width divisible by 4, got {width}")
    quarter = width // 4
    omega = 1.0 / 10000 ** (torch.arange(quarter, dtype=torch.float64) / quarter)
    ys, xs = torch.meshgrid(torch.arange(grid, dtype=torch.float64), torch.arange(grid, dtype=torch.float64),
                            indexing="ij")
    parts = []
    for coord in (ys.reshape(-1), xs.reshape(-1)):
        phase = coord[:, None] * omega[None]
        parts += [phase.sin(), phase.cos()]
    return torch.cat(parts, dim=1).float()


class ViTBlock(nn.Module):
    def __init__(self, width: int, heads: int, mlp_ratio: int):
        super().__init__()
        self.norm1 = nn.LayerNorm(width, eps=1e-6)
        self.attn = SelfAttention(width, heads, width // heads, causal=False, qkv_bias=True)
        self.norm2 = nn.LayerNorm(width, eps=1e-6)
        self.mlp = nn.Sequential(nn.Linear(width, mlp_ratio * width), nn.GELU(), nn.Linear(mlp_ratio * width, width))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.attn(self.norm1(x))
        return x + self.mlp(self.norm2(x))


class ViTEncoder(nn.Module):
    """float (B, 3, R, R) -> (B, width) CLS features."""

    def __init__(self, resolution: int, patch_size: int, width: int, depth: int, heads: int, mlp_ratio: int,
                 pos_init: str = "trunc_normal"):
        super().__init__()
        if resolution % patch_size:
            raise ValueError(f"resolution {resolution} is not a multiple of patch size {patch_size}")
        self.resolution, self.width = resolution, width
        num_patches = (resolution // patch_size) ** 2
        self.patch_embed = nn.Conv2d(3, width, kernel_size=patch_size, stride=patch_size)
        self.cls_token = nn.Parameter(torch.zeros(1, 1, width))
        self.pos_embed = nn.Parameter(torch.zeros(1, num_patches + 1, width))
        self.blocks = nn.ModuleList([ViTBlock(width, heads, mlp_ratio) for _ in range(depth)])
        self.norm = nn.LayerNorm(width, eps=1e-6)
        if pos_init not in POS_INITS:
            raise ValueError(f"unknown position-embedding start {pos_init!r}; known: {', '.join(POS_INITS)}")
        self._init_weights(pos_init, resolution // patch_size)

    def _init_weights(self, pos_init: str, grid: int) -> None:
        """ViT initialisation: truncated normal (std 0.02) weights and CLS token, zero biases; the
        position embedding by ``pos_init``."""
        for m in self.modules():
            if isinstance(m, (nn.Linear, nn.Conv2d)):
                nn.init.trunc_normal_(m.weight, std=0.02)
                if m.bias is not None:
                    nn.init.zeros_(m.bias)
        nn.init.trunc_normal_(self.cls_token, std=0.02)
        if pos_init == "sincos":
            with torch.no_grad():
                self.pos_embed.zero_()
                self.pos_embed[0, 1:] = sincos_2d(grid, self.width)
        else:
            nn.init.trunc_normal_(self.pos_embed, std=0.02)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.shape[-2:] != (self.resolution, self.resolution):
            raise ValueError(f"encoder expects {self.resolution}x{self.resolution} frames, got {tuple(x.shape[-2:])}")
        tokens = self.patch_embed(x).flatten(2).transpose(1, 2)
        tokens = torch.cat([self.cls_token.expand(tokens.shape[0], -1, -1), tokens], dim=1) + self.pos_embed
        for block in self.blocks:
            tokens = block(tokens)
        return self.norm(tokens[:, 0])
