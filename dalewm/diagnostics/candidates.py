"""Seeded candidate populations and subsamples, identical for every model.

Why: a variant comparison is paired over candidates too: every model must rank the *same* action
sequences of the same pair. A pair's random population depends only on (seed, purpose, pair index)
and is drawn from N(0, I) in z-scored action-block space, in float32. Before anything scores it, the
diagnostics project it onto the task's action box with the model's action statistics
(``dalewm.planning.projection.project_blocks``): the projected float32 candidate decodes to raw actions
inside the box that re-encode to it bit for bit, so the model (which scores the float32 candidate) and
the simulator rollout (which executes its decoded raw actions) see identical actions. Unprojected,
N(0, I) draws beyond the box would be clipped by the simulator but not for the model.
"""

from __future__ import annotations

import numpy as np

_TAG = {"plan_real": 0xA11, "cem_random": 0xC30, "cem_mid": 0xC31}


def _rng(seed: int, purpose: str, pair: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed), _TAG[purpose], int(pair)]))


def random_candidates(seed: int, num_pairs: int, num_candidates: int, horizon: int, block_dim: int) -> np.ndarray:
    """(P, N, H, block_dim) float32 standard-normal candidates; pair i's draw depends on (seed, i) only."""
    if min(num_pairs, num_candidates, horizon, block_dim) < 1:
        raise ValueError("candidate population sizes must be positive")
    return np.stack([_rng(seed, "plan_real", i).standard_normal((num_candidates, horizon, block_dim))
                     for i in range(num_pairs)]).astype(np.float32)


def subsample(seed: int, purpose: str, pair: int, population: int, k: int) -> np.ndarray:
    """``min(k, population)`` sorted indices drawn uniformly without replacement from ``population``."""
    k = min(int(k), int(population))
    return np.sort(_rng(seed, purpose, pair).choice(population, size=k, replace=False))
