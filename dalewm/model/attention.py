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
        return self.attend(x)[0]

    def attend(self, x: torch.Tensor, past: tuple[torch.Tensor, torch.Tensor] | None = None,
               last_only: bool = False) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        """Attention outputs and this call's keys and values (N, heads, T, head_dim), for decoding.

        ``past`` holds the keys and values of earlier tokens: x is then the newest token(s), which
        attend to all earlier ones (incremental causal decoding). ``last_only`` returns the output
        of the last token only, (N, 1, dim), which is all an autoregressive rollout reads.
        """
        n, t, _ = x.shape
        q, k, v = self.qkv(x).view(n, t, 3, self.heads, self.head_dim).permute(2, 0, 3, 1, 4)
        if past is not None:
            if t != 1:
                raise ValueError(f"decoding with cached keys takes one new token, got {t}")
            k, v = torch.cat([past[0], k], dim=2), torch.cat([past[1], v], dim=2)
        causal = self.causal and past is None
        if last_only and t > 1:
            q, causal = q[:, :, -1:], False      # the last token attends to every token anyway
        y = F.scaled_dot_product_attention(q, k, v, dropout_p=self.dropout if self.training else 0.0,
                                           is_causal=causal)
        out = self.out_drop(self.out(y.transpose(1, 2).reshape(n, q.shape[2], self.heads * self.head_dim)))
        return out, (k, v)
