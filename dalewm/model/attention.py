"""Multi-head self-attention on F.scaled_dot_product_attention, shared by the ViT and the predictor."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class SelfAttention(nn.Module):
    """(N, T, dim) -> (N, T, dim); ``causal`` lets token t attend to tokens <= t only."""

    def __init__(self, dim: int, heads: int, head_dim: int, *, causal: bool, qkv_bias: bool = True,
                 dropout: float = 0.0):
        super().__init__()
        self.heads, self.head_dim, self.causal, self.dropout = heads, head_dim, causal, dropout
        inner = heads * head_dim
        self.qkv = nn.Linear(dim, 3 * inner, bias=qkv_bias)
        self.out = nn.Linear(inner, dim)
        self.out_drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        n, t, _ = x.shape
        q, k, v = self.qkv(x).view(n, t, 3, self.heads, self.head_dim).permute(2, 0, 3, 1, 4)
        y = F.scaled_dot_product_attention(q, k, v, dropout_p=self.dropout if self.training else 0.0,
                                           is_causal=self.causal)
        return self.out_drop(self.out(y.transpose(1, 2).reshape(n, t, self.heads * self.head_dim)))
