"""Projection of z-scored action blocks onto the executable set: what the model scores is what runs.

A candidate z (z-scored action blocks, float32) is executed as ``clip(decode(z))``: the raw actions
``z * std + mean`` clipped to the task's action box (``ActionNormalizer.to_raw``). Scoring z itself
would show the model actions that never run (on TwoRoom 17% of N(0, I) coordinates lie beyond the
box, at z-values the model never saw in training). So every candidate is first replaced by

    z' = encode(clip(decode(z))),  encode(raw) = (raw - mean) / std,

computed in float64 with the very operations of ``ActionNormalizer`` (multiply, add, clip, subtract,
divide: each correctly rounded, the same on numpy and torch, CPU and GPU) and rounded once to float32.
Where that rounding puts the decoded action a hair outside the box (a clipped coordinate rounded
outward), z' moves one float32 step inward, so the decoded z' lies inside the box and execution
clips nothing. z' is then a fixed point: decoding, clipping and re-encoding it gives z' bit for bit,
so the model, the simulator and whatever stores the candidate see identical actions. One round
almost always lands on a fixed point; where float64 cancellation (|z| tiny against |mean| / std)
moves it by one float32 step the round is repeated. Every step is monotone in z, so the rounds move
each coordinate one way and stop after finitely many (at most ``MAX_ROUNDS``, in practice 1).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import torch

from dalewm.data.normalization import ActionNormalizer

MAX_ROUNDS = 64
Projector = Callable[[torch.Tensor], torch.Tensor]
"""project(candidates (R, S, H, block_dim) float32) -> the projected candidates, same shape and device."""


def _block_params(normalizer: ActionNormalizer) -> np.ndarray:
    """(4, block_dim) float64: mean, std, low, high per coordinate of a block (raw dimension fastest)."""
    reps = int(normalizer.frameskip)
    return np.stack([np.tile(np.asarray(v, dtype=np.float64), reps)
                     for v in (normalizer.mean, normalizer.std, normalizer.low, normalizer.high)])


def _round(z: torch.Tensor, mean, std, low, high) -> torch.Tensor:
    raw = z.double() * std + mean                                  # decode, as ActionNormalizer.to_raw
    raw = torch.minimum(torch.maximum(raw, low), high)             # np.clip(raw, low, high)
    z = ((raw - mean) / std).to(torch.float32)                     # encode, as ActionNormalizer.to_blocks
    for _ in range(MAX_ROUNDS):                                    # decoded just outside the box: step inward
        raw = z.double() * std + mean
        above, below = raw > high, raw < low
        if not bool((above | below).any()):
            return z
        z = torch.where(above, torch.nextafter(z, torch.full_like(z, -torch.inf)),
                        torch.where(below, torch.nextafter(z, torch.full_like(z, torch.inf)), z))
    raise RuntimeError(f"action projection did not land inside the box in {MAX_ROUNDS} steps")


def _fixed_point(z: torch.Tensor, mean, std, low, high) -> torch.Tensor:
    current = _round(z, mean, std, low, high)
    for _ in range(MAX_ROUNDS):
        again = _round(current, mean, std, low, high)
        if torch.equal(again, current):
            return current
        current = again
    raise RuntimeError(f"action projection did not reach a fixed point in {MAX_ROUNDS} rounds")


def projector(normalizers: Sequence[ActionNormalizer], device: torch.device | str = "cpu") -> Projector:
    """The projection of candidates (R, S, H, block_dim) whose request r executes with ``normalizers[r]``."""
    if not normalizers:
        raise ValueError("projector needs one normalizer per request")
    dims = {n.block_dim for n in normalizers}
    if len(dims) != 1:
        raise ValueError(f"requests of one batch decode different block sizes: {sorted(dims)}")
    params = torch.from_numpy(np.stack([_block_params(n) for n in normalizers]))  # (R, 4, block_dim)
    params = params.to(device)
    mean, std, low, high = (params[:, i, None, None, :] for i in range(4))      # each (R, 1, 1, block_dim)
    r, block_dim = len(normalizers), dims.pop()

    def project(candidates: torch.Tensor) -> torch.Tensor:
        if candidates.ndim != 4 or candidates.shape[0] != r or candidates.shape[-1] != block_dim:
            raise ValueError(f"candidates must be ({r}, S, H, {block_dim}), got {tuple(candidates.shape)}")
        return _fixed_point(candidates, mean, std, low, high)

    return project


def project_blocks(blocks: np.ndarray, normalizer: ActionNormalizer) -> np.ndarray:
    """``blocks`` (..., H, block_dim) projected onto ``normalizer``'s action box, float32 (see module doc)."""
    blocks = np.asarray(blocks, dtype=np.float32)
    if blocks.ndim < 2 or blocks.shape[-1] != normalizer.block_dim:
        raise ValueError(f"action blocks must be (..., H, {normalizer.block_dim}), got {blocks.shape}")
    mean, std, low, high = torch.from_numpy(_block_params(normalizer))
    return _fixed_point(torch.from_numpy(blocks.copy()), mean, std, low, high).numpy()


def clipped_fraction(blocks: np.ndarray, normalizer: ActionNormalizer) -> float:
    """Fraction of the coordinates of ``blocks`` whose raw action lies outside the box (clipped at execution)."""
    blocks = np.asarray(blocks, dtype=np.float64)
    mean, std, low, high = _block_params(normalizer)
    raw = blocks * std + mean
    return float(((raw < low) | (raw > high)).mean())
