"""The soft-margin consistency check of Corollary 1 (paper appendix F), per pair of candidates.

Like the paper's analysis it uses the UNSQUARED latent distance c_lat = sqrt(latent cost) (squaring
changes no ranking). Per pair of (start, goal), over its N candidates:
  kappa = sum c_lat c_real / sum c_real^2 (OLS through the origin; NaN when every real cost is 0),
  eta_i = |c_lat_i - kappa c_real_i|,
  p = fraction of the candidate pairs with distinct real costs (c_real_i < c_real_j) that satisfy the
      soft margin kappa (c_real_j - c_real_i) > eta_i + eta_j (NaN when no real costs differ),
  tau_a = Kendall tau_a of (c_lat, c_real) (tied pairs count zero),
  q = fraction of the N (N - 1) / 2 candidate pairs whose real costs differ,
  holds = tau_a >= q (2p - 1), the tie-aware bound (each margin pair is concordant, so it must hold;
      it checks the implementation and the numbers, and is False where p is NaN).
For the oracle (c_lat = c_real exactly for the real cost it plans on: ``pose`` on PushT, ``paper``
elsewhere) kappa = 1, eta = 0 and p = 1. Which real costs count as
distinct (for p, q and tau_a) follows the tie groups of ``dalewm.diagnostics.ranks.tie_groups`` at
``tie_tolerance``, as for the Spearman diagnostics; kappa, eta and the margins use the costs themselves.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dalewm.diagnostics.pairs import add_pairs
from dalewm.diagnostics.ranks import kendall_tau_a, tie_groups
from dalewm.diagnostics.real_cost import real_cost_stage
from dalewm.envs.real_costs import PAPER
from dalewm.results import PerUnit, StageResult

# Slack for the bound check: tau_a and q (2p - 1) are ratios of integer counts over one denominator.
BOUND_TOLERANCE = 1e-12


@dataclass(frozen=True)
class MarginCheck:
    kappa: np.ndarray   # (P,)
    eta: np.ndarray     # (P, N)
    p: np.ndarray       # (P,)
    tau_a: np.ndarray   # (P,)
    q: np.ndarray       # (P,)
    holds: np.ndarray   # (P,) bool


def margin_check(latent_cost: np.ndarray, real_cost: np.ndarray, tie_tolerance: float = 0.0) -> MarginCheck:
    """Per-pair kappa, eta, p, tau_a, q and the bound, from squared latent costs and real costs (P, N)."""
    latent_cost = np.asarray(latent_cost, dtype=np.float64)
    real = np.asarray(real_cost, dtype=np.float64)
    if latent_cost.shape != real.shape or latent_cost.ndim != 2 or latent_cost.shape[1] < 2:
        raise ValueError(f"margin check needs (P, N >= 2) costs of one shape, got {latent_cost.shape}, {real.shape}")
    if np.any(latent_cost < 0):
        raise ValueError("latent costs are squared distances and cannot be negative")
    lat = np.sqrt(latent_cost)
    denom = (real * real).sum(1)
    with np.errstate(invalid="ignore", divide="ignore"):
        kappa = np.where(denom > 0, (lat * real).sum(1) / denom, np.nan)
    eta = np.abs(lat - kappa[:, None] * real)
    groups = tie_groups(real, tie_tolerance)
    i, j = np.triu_indices(real.shape[1], k=1)
    d_real = real[:, j] - real[:, i]            # |d_real| is the margin of the pair, whichever comes first
    distinct = groups[:, j] != groups[:, i]
    with np.errstate(invalid="ignore"):
        satisfied = distinct & (kappa[:, None] * np.abs(d_real) > eta[:, i] + eta[:, j])
    n_distinct = distinct.sum(1)
    with np.errstate(invalid="ignore", divide="ignore"):
        p = np.where(n_distinct > 0, satisfied.sum(1) / n_distinct, np.nan)
    q = n_distinct / len(i)
    tau = np.asarray(kendall_tau_a(lat, groups), dtype=np.float64).reshape(-1)
    with np.errstate(invalid="ignore"):
        holds = np.isfinite(p) & (tau >= q * (2 * p - 1) - BOUND_TOLERANCE)
    return MarginCheck(kappa, eta, p, tau, q, holds)



def margin_result(latent_cost: np.ndarray, real_cost: np.ndarray, pairs_array: np.ndarray,
                  tie_tolerance: float = 0.0, real_cost_name: str = PAPER) -> StageResult:
    """StageResult 'margin' (or 'margin.<real cost>' for another than the paper's real cost): per-pair
    arrays and the means of p, kappa and tau_a over defined pairs."""
    check = margin_check(latent_cost, real_cost, tie_tolerance)
    out = real_cost_stage("margin", real_cost_name)
    add_pairs(out, pairs_array)
    for name in ("kappa", "p", "tau_a", "q", "holds"):
        out.add_array(name, ("pair",), getattr(check, name))
    out.add_array("eta", ("pair", "candidate"), check.eta)
    for array in ("p", "kappa", "tau_a"):
        values = getattr(check, array)
        ok = np.isfinite(values)
        out.add_metric(f"margin_{array}", float(values[ok].mean()) if ok.any() else float("nan"), int(ok.sum()),
                       PerUnit(array))
    defined = np.isfinite(check.p)
    gap = check.tau_a[defined] - check.q[defined] * (2 * check.p[defined] - 1)
    out.attrs.update(
        bound_holds=int(check.holds.sum()), bound_checked=int(defined.sum()),
        bound_gap_mean=float(gap.mean()) if len(gap) else float("nan"),
        q_mean=float(check.q.mean()),
    )
    return out
