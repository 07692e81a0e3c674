"""Z-scoring of actions and task states with training-split statistics, and action blocks.

A model action is a block of ``frameskip`` raw actions, each raw action z-scored per dimension with
the training split's mean and std, then concatenated: block_dim = frameskip x raw action dim.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

STD_FLOOR = 1e-6  # a constant dimension keeps unit scale instead of dividing by zero


@dataclass(frozen=True)
class NormStats:
    action_mean: np.ndarray      # (A,)
    action_std: np.ndarray       # (A,)
    task_state_mean: np.ndarray  # (Dt,)
    task_state_std: np.ndarray   # (Dt,)

    @staticmethod
    def fit(actions: np.ndarray, task_states: np.ndarray) -> "NormStats":
        """Statistics over rows of the training split (rows without an action must be excluded)."""
        if not np.all(np.isfinite(actions)):
            raise ValueError("NormStats.fit: actions contain NaN or Inf (exclude each episode's last row)")
        return NormStats(
            actions.mean(0), np.maximum(actions.std(0), STD_FLOOR),
            task_states.mean(0), np.maximum(task_states.std(0), STD_FLOOR),
        )

    def to_dict(self) -> dict:
        return {k: np.asarray(v, dtype=np.float64).tolist() for k, v in asdict(self).items()}

    @staticmethod
    def from_dict(d: dict) -> "NormStats":
        return NormStats(**{k: np.asarray(d[k], dtype=np.float64) for k in
                            ("action_mean", "action_std", "task_state_mean", "task_state_std")})


@dataclass(frozen=True)
class ActionNormalizer:
    """Maps raw action sequences to z-scored blocks and back (clipping to the task's action box)."""

    mean: np.ndarray
    std: np.ndarray
    low: np.ndarray
    high: np.ndarray
    frameskip: int = 5

    @property
    def raw_dim(self) -> int:
        return int(self.mean.shape[0])

    @property
    def block_dim(self) -> int:
        return self.frameskip * self.raw_dim

    def to_blocks(self, raw: np.ndarray) -> np.ndarray:
        """(..., H * frameskip, A) raw actions -> (..., H, frameskip * A) z-scored blocks."""
        raw = np.asarray(raw, dtype=np.float64)
        if raw.shape[-1] != self.raw_dim or raw.shape[-2] % self.frameskip:
            raise ValueError(f"raw actions must be (..., k*{self.frameskip}, {self.raw_dim}), got {raw.shape}")
        z = (raw - self.mean) / self.std
        return z.reshape(*raw.shape[:-2], raw.shape[-2] // self.frameskip, self.block_dim)

    def to_raw(self, blocks: np.ndarray) -> np.ndarray:
        """(..., H, frameskip * A) z-scored blocks -> (..., H * frameskip, A) raw actions, clipped."""
        blocks = np.asarray(blocks, dtype=np.float64)
        if blocks.shape[-1] != self.block_dim:
            raise ValueError(f"action blocks must end in {self.block_dim}, got {blocks.shape}")
        raw = blocks.reshape(*blocks.shape[:-2], blocks.shape[-2] * self.frameskip, self.raw_dim)
        return np.clip(raw * self.std + self.mean, self.low, self.high)
