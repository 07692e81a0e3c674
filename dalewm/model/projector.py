"""The projector MLP (Linear, BatchNorm1d, GELU, Linear) after the encoder and after the predictor."""

from __future__ import annotations

import torch
from torch import nn


class Projector(nn.Module):
    """(..., dim_in) -> (..., dim_out); BatchNorm1d normalises over all leading positions together."""

    def __init__(self, dim_in: int, hidden: int, dim_out: int):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(dim_in, hidden), nn.BatchNorm1d(hidden), nn.GELU(),
                                 nn.Linear(hidden, dim_out))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        lead = x.shape[:-1]
        return self.net(x.reshape(-1, x.shape[-1])).reshape(*lead, -1)
