"""Observations: a batch of frames (pixels) and the simulator states they were rendered from.

It lives at the top of ``dalewm`` rather than in ``dalewm.planning`` because every layer reads
observations: the world models encode them, the planner and the oracle plan from them, and the
diagnostics and workers pass them around. Keeping it here lets ``dalewm.model`` use it without
importing the planning layer above it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Observations:
    """A batch of observations. Learned models read ``pixels``; only the oracle reads ``state``."""

    pixels: np.ndarray  # (B, H, W, 3) uint8
    state: np.ndarray   # (B, state_dim) float64: the full simulator state of each frame

    def __post_init__(self):
        if self.pixels.ndim != 4 or self.pixels.shape[-1] != 3 or self.pixels.dtype != np.uint8:
            raise ValueError(f"pixels must be uint8 (B, H, W, 3), got {self.pixels.dtype} {self.pixels.shape}")
        if self.state.ndim != 2 or self.state.shape[0] != self.pixels.shape[0]:
            raise ValueError(f"state must be (B, D) with B = {self.pixels.shape[0]}, got {self.state.shape}")

    def __len__(self) -> int:
        return self.pixels.shape[0]

    def take(self, index) -> "Observations":
        return Observations(np.ascontiguousarray(self.pixels[index]), np.ascontiguousarray(self.state[index]))

    @staticmethod
    def concat(parts: "list[Observations]") -> "Observations":
        return Observations(np.concatenate([p.pixels for p in parts]), np.concatenate([p.state for p in parts]))
