"""Rank statistics with exact-tie handling: average ranks, Spearman, Kendall tau_a, distinct counts.

Why one place: every alignment number of the paper (Plan-Real, CEM-stage, the margin check, the
displacement signature) is a rank statistic, and each must treat ties the same way. Ties get their
average rank; a vector with a single distinct value has no ranking, so its Spearman is undefined (NaN)
and the pair is excluded and counted by the caller; a row containing NaN or Inf is undefined too.
Kendall tau_a counts tied pairs as zero and is defined for any N >= 2.

Ties are exact equality here. Real costs first go through ``tie_groups`` with a small tolerance: the
paper's Cube candidates that never touch the cube tie exactly, but a MuJoCo contact solver leaves the
resting cube's position jittering by ~1e-13 m from one arm motion to the next, and ranking that
jitter would be ranking noise. ``tie_groups`` replaces each value by the index of its tie group (sorted
neighbours at most ``tol`` apart are one group), which keeps the order and makes near-ties exact.

All functions work along the last axis, so (P, N) arrays give one statistic per pair.
"""

from __future__ import annotations

import numpy as np
from scipy.stats import rankdata


def average_ranks(x: np.ndarray) -> np.ndarray:
    """Ranks 1..N along the last axis, ties sharing their average rank (float64)."""
    return rankdata(np.asarray(x, dtype=np.float64), method="average", axis=-1)


def tie_groups(x: np.ndarray, tol: float = 0.0) -> np.ndarray:
    """Each value replaced by its tie group's index (0, 1, ... in increasing order) along the last axis.

    Sorted neighbours at most ``tol`` apart belong to one group (single linkage; ``tol = 0``: exact
    ties). NaN stays NaN. Rank statistics of the result are those of ``x`` with near-ties made exact.
    """
    if tol < 0:
        raise ValueError(f"a tie tolerance must be >= 0, got {tol}")
    x = np.asarray(x, dtype=np.float64)
    order = np.argsort(x, axis=-1, kind="stable")
    xs = np.take_along_axis(x, order, axis=-1)
    starts = np.diff(xs, axis=-1) > tol
    sorted_ids = np.concatenate([np.zeros((*x.shape[:-1], 1)), np.cumsum(starts, axis=-1)], axis=-1)
    out = np.empty_like(sorted_ids)
    np.put_along_axis(out, order, sorted_ids, axis=-1)
    return np.where(np.isnan(x), np.nan, out)


def distinct_counts(x: np.ndarray, tol: float = 0.0) -> np.ndarray:
    """Number of distinct values (tie groups at ``tol``) along the last axis, int64 of shape x.shape[:-1].

    NaN values are not counted.
    """
    x = np.asarray(x, dtype=np.float64)
    if x.shape[-1] == 0:
        return np.zeros(x.shape[:-1], dtype=np.int64)
    groups = tie_groups(x, tol)
    finite = ~np.isnan(groups)
    return np.where(finite.any(-1), np.max(np.where(finite, groups, -1.0), axis=-1) + 1, 0).astype(np.int64)


def _defined(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    finite = np.isfinite(a).all(-1) & np.isfinite(b).all(-1)
    varies = (np.ptp(np.where(np.isfinite(a), a, 0.0), axis=-1) > 0) & \
             (np.ptp(np.where(np.isfinite(b), b, 0.0), axis=-1) > 0)
    return finite & varies


def _check_pair(a, b) -> tuple[np.ndarray, np.ndarray]:
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape or a.ndim == 0:
        raise ValueError(f"rank statistics need two arrays of one shape (..., N), got {a.shape} and {b.shape}")
    if a.shape[-1] < 2:
        raise ValueError(f"rank statistics need at least 2 values per row, got {a.shape[-1]}")
    return a, b


def spearman(a, b) -> np.ndarray:
    """Spearman correlation along the last axis with average ranks; NaN where a row is undefined.

    Pearson correlation of the average ranks (for ties this is what scipy.stats.spearmanr computes).
    Undefined: either row constant (one distinct value) or containing NaN/Inf.
    """
    a, b = _check_pair(a, b)
    ok = _defined(a, b)
    out = np.full(a.shape[:-1], np.nan)
    if not ok.any():
        return out if out.ndim else float(out)
    ra = average_ranks(a[ok])
    rb = average_ranks(b[ok])
    ra -= ra.mean(-1, keepdims=True)
    rb -= rb.mean(-1, keepdims=True)
    r = (ra * rb).sum(-1) / np.sqrt((ra * ra).sum(-1) * (rb * rb).sum(-1))
    out[ok] = np.clip(r, -1.0, 1.0)
    return out if out.ndim else float(out)


def concordance_signs(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """sign(a_i - a_j) * sign(b_i - b_j) for every unordered pair i < j: (..., N (N - 1) / 2)."""
    i, j = np.triu_indices(a.shape[-1], k=1)
    return np.sign(a[..., i] - a[..., j]) * np.sign(b[..., i] - b[..., j])


def kendall_tau_a(a, b) -> np.ndarray:
    """Kendall tau_a along the last axis: mean concordance sign over all N (N - 1) / 2 pairs, ties = 0.

    NaN only for rows with NaN/Inf; a constant row gives 0 (all its pairs are ties).
    """
    a, b = _check_pair(a, b)
    finite = np.isfinite(a).all(-1) & np.isfinite(b).all(-1)
    tau = concordance_signs(np.where(np.isfinite(a), a, 0.0), np.where(np.isfinite(b), b, 0.0)).mean(-1)
    out = np.where(finite, tau, np.nan)
    return out if out.ndim else float(out)
