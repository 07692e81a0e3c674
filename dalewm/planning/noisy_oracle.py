"""The noisy oracle: the simulator as world model, with Gaussian error of known size on its predictions.

Why: a diagnostic is only readable against what a model with a known error scores on it. The noisy
oracle predicts the true next latents (``OracleWorldModel``: the task state, or on PushT the pose
latent, all in pixels on PushT and TwoRoom) plus independent N(0, sigma^2) error on every predicted
coordinate; its encoder is exact. Running it through every diagnostic at a few sigmas shows how each
diagnostic responds to a known prediction error (``elite ~ 0`` is then read against the sigma that
gives it), and which diagnostics do not respond at all (those that read the encoder alone).

The error of a candidate is a deterministic function of (noise seed, the request's start state, the
candidate's actions, block, coordinate): a hash, not a stream, so the same candidate gets the same
error in any batch, on any worker and in any order (``batch_invariant`` holds), and sigma = 0 is the
oracle bit for bit.
"""

from __future__ import annotations

import numpy as np
import torch

from dalewm.planning.oracle import OracleWorldModel

_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)


def _mix(x: np.ndarray) -> np.ndarray:
    """splitmix64's finaliser: a bijection of uint64 whose output bits all depend on every input bit."""
    x = (x ^ (x >> np.uint64(30))) * _M1
    x = (x ^ (x >> np.uint64(27))) * _M2
    return x ^ (x >> np.uint64(31))


def row_keys(rows: np.ndarray, seed: int) -> np.ndarray:
    """(N, K) float64 -> (N,) uint64: a hash of each row's exact bits and ``seed``."""
    bits = np.ascontiguousarray(rows, dtype=np.float64).view(np.uint64)
    with np.errstate(over="ignore"):
        h = np.full(len(bits), _mix(np.uint64(int(seed) & 0xFFFFFFFFFFFFFFFF) + _GOLDEN), dtype=np.uint64)
        for j in range(bits.shape[1]):
            h = _mix(h ^ (bits[:, j] + _GOLDEN * np.uint64(j + 1)))
    return h


def hashed_normals(keys: np.ndarray, count: int) -> np.ndarray:
    """(N,) uint64 keys -> (N, count) standard normals, each a function of its key and index alone
    (Box-Muller on two 53-bit uniforms drawn by hashing (key, 2i) and (key, 2i + 1))."""
    with np.errstate(over="ignore"):
        idx = np.arange(2 * count, dtype=np.uint64)[None, :]
        u = (_mix(keys[:, None] + _GOLDEN * (idx + np.uint64(1))) >> np.uint64(11)).astype(np.float64)
    u = (u + 0.5) / float(1 << 53)  # in (0, 1): the log below is finite
    u1, u2 = u[:, 0::2], u[:, 1::2]
    return np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2)


class NoisyOracleWorldModel(OracleWorldModel):
    """``OracleWorldModel`` whose rollout adds N(0, sigma^2) error to every predicted latent coordinate."""

    def __init__(self, task_name: str, resolution: int, norm, sigma: float, noise_seed: int = 0, **kwargs):
        super().__init__(task_name, resolution, norm, **kwargs)
        if not np.isfinite(sigma) or sigma < 0:
            raise ValueError(f"sigma must be a finite number >= 0, got {sigma}")
        self.sigma = float(sigma)
        self.noise_seed = int(noise_seed)

    def rollout(self, context: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        latents = super().rollout(context, actions)
        if self.sigma == 0.0:
            return latents
        states = np.asarray(torch.as_tensor(context).cpu().numpy(), dtype=np.float64)
        blocks = np.asarray(torch.as_tensor(actions).cpu().numpy(), dtype=np.float64)
        r, s, h, _ = blocks.shape
        rows = np.concatenate([np.repeat(states, s, axis=0), blocks.reshape(r * s, -1)], axis=1)
        noise = hashed_normals(row_keys(rows, self.noise_seed), h * self.latent_dim)
        return latents + torch.from_numpy(self.sigma * noise.reshape(r, s, h, self.latent_dim))
