"""Affine ridge regression in closed form and the R^2 it is scored with (the paper's linear probes).

Why these exact definitions: the paper's probes are "closed-form least squares with l2 coefficient
1e-4 and an intercept" and were scored with scikit-learn, so this reproduces sklearn's ``Ridge(alpha)``
(penalty alpha * ||W||^2 added to the *summed* squared error, intercept not penalised: fit on centred
data, intercept = mean(y) - mean(x) W) and ``r2_score`` with its default ``uniform_average``: for a
multi-output target, R^2 is the mean over outputs of 1 - SSE_k / SST_k, SST_k taken around the test
mean of output k (so each state coordinate or action dimension counts equally, whatever its units).
An output that is constant on the test set scores 1 if predicted exactly, else 0 (sklearn's
``force_finite``). Everything in float64.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

RIDGE_L2 = 1e-4


@dataclass(frozen=True)
class AffineRidge:
    coef: np.ndarray       # (F, K)
    intercept: np.ndarray  # (K,)

    def predict(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(x, dtype=np.float64) @ self.coef + self.intercept


def _as_2d(y: np.ndarray) -> np.ndarray:
    y = np.asarray(y, dtype=np.float64)
    return y[:, None] if y.ndim == 1 else y


def fit_ridge(x: np.ndarray, y: np.ndarray, l2: float = RIDGE_L2) -> AffineRidge:
    """Minimise ||y - x W - b||^2 + l2 ||W||^2 over W and b (b unpenalised)."""
    x = np.asarray(x, dtype=np.float64)
    y = _as_2d(y)
    if x.ndim != 2 or x.shape[0] != y.shape[0] or x.shape[0] < 2:
        raise ValueError(f"ridge needs x (N, F) and y (N, K) with N >= 2, got {x.shape} and {y.shape}")
    if l2 < 0:
        raise ValueError(f"the ridge penalty must be >= 0, got {l2}")
    x_mean, y_mean = x.mean(0), y.mean(0)
    xc, yc = x - x_mean, y - y_mean
    gram = xc.T @ xc
    gram[np.diag_indices_from(gram)] += l2
    rhs = xc.T @ yc
    try:
        coef = scipy.linalg.solve(gram, rhs, assume_a="pos")
    except (np.linalg.LinAlgError, scipy.linalg.LinAlgError):
        coef = np.linalg.lstsq(gram, rhs, rcond=None)[0]  # singular (l2 = 0 on rank-deficient x)
    return AffineRidge(coef, y_mean - x_mean @ coef)


CONSTANT_RTOL = 1e-9


def r2_per_output(y_true: np.ndarray, y_pred: np.ndarray) -> np.ndarray:
    """1 - SSE_k / SST_k per output k (constant outputs: 1 if exact, else 0, as sklearn).

    An output counts as constant when its spread is at the level of floating-point jitter (relative
    ``CONSTANT_RTOL`` of its magnitude): a block at rest that a contact solver leaves wobbling by 1e-13 px
    has no variance to explain, and 1 - SSE/SST would be a meaningless -1e16.
    """
    y_true, y_pred = _as_2d(y_true), _as_2d(y_pred)
    if y_true.shape != y_pred.shape:
        raise ValueError(f"R^2 needs equal shapes, got {y_true.shape} and {y_pred.shape}")
    sse = ((y_true - y_pred) ** 2).sum(0)
    sst = ((y_true - y_true.mean(0)) ** 2).sum(0)
    jitter = len(y_true) * (CONSTANT_RTOL * np.maximum(1.0, np.abs(y_true).max(0, initial=0.0))) ** 2
    out = np.where(sse <= jitter, 1.0, 0.0)
    varies = sst > jitter
    out[varies] = 1.0 - sse[varies] / sst[varies]
    return out


def r2_score(y_true: np.ndarray, y_pred: np.ndarray) -> float:
    """Uniform average over outputs of the per-output R^2 (sklearn's default)."""
    return float(r2_per_output(y_true, y_pred).mean())
