"""Elite-neighbourhood local latent geometry (paper appendix E).

Within one pair's final CEM elites: d_z = pairwise L2 distances of the predicted final latents (what
the planner scores against the goal latent), d_s = pairwise diagonal-Mahalanobis distances of the real
final task states, ||(s_i - s_j) / sigma||_2 with sigma the training split's per-coordinate task-state
std, and rho = d_z / d_s over the pairs with d_s > 0. A locally isotropic latent has nearly constant
rho. Per pair: rho mean, CV = std(rho) / mean(rho) (population std, ddof = 0), log spread =
ln(p95 / p5) of rho (linear-interpolated percentiles), and Pearson(ln d_z, ln d_s) over the pairs with
d_s > 0 and d_z > 0. A statistic with too few usable distances (or a constant input) is NaN.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dalewm.diagnostics.pairs import add_pairs
from dalewm.results import PerUnit, StageResult

MIN_DISTANCES = 2  # a per-pair statistic needs at least this many usable elite distances


@dataclass(frozen=True)
class EliteGeometry:
    rho_mean: float
    rho_cv: float
    log_spread: float
    pearson_log: float
    distances: int  # elite pairs with d_s > 0 (the support of rho)


def pairwise_distances(x: np.ndarray, scale: np.ndarray | None = None) -> np.ndarray:
    """Distances over unordered pairs i < j of the rows of ``x`` (E, D), each coordinate divided by scale."""
    x = np.asarray(x, dtype=np.float64)
    if scale is not None:
        x = x / np.asarray(scale, dtype=np.float64)
    i, j = np.triu_indices(x.shape[0], k=1)
    return np.linalg.norm(x[i] - x[j], axis=-1)


def _pearson(a: np.ndarray, b: np.ndarray) -> float:
    if len(a) < MIN_DISTANCES or np.ptp(a) == 0 or np.ptp(b) == 0:
        return float("nan")
    a, b = a - a.mean(), b - b.mean()
    return float(np.clip((a * b).sum() / np.sqrt((a * a).sum() * (b * b).sum()), -1.0, 1.0))


def elite_geometry(latents: np.ndarray, task_states: np.ndarray, sigma: np.ndarray) -> EliteGeometry:
    """The four statistics of one pair's elites: latents (E, D), real final task states (E, Dt)."""
    latents, task_states = np.asarray(latents), np.asarray(task_states)
    if latents.ndim != 2 or task_states.ndim != 2 or latents.shape[0] != task_states.shape[0]:
        raise ValueError(f"elite geometry needs latents (E, D) and task states (E, Dt), "
                         f"got {latents.shape} and {task_states.shape}")
    sigma = np.asarray(sigma, dtype=np.float64)
    if sigma.shape != (task_states.shape[1],) or np.any(sigma <= 0):
        raise ValueError(f"sigma must be ({task_states.shape[1]},) and positive, got {sigma}")
    d_z = pairwise_distances(latents)
    d_s = pairwise_distances(task_states, sigma)
    keep = d_s > 0
    rho = d_z[keep] / d_s[keep]
    nan = float("nan")
    if len(rho) < MIN_DISTANCES:
        return EliteGeometry(nan, nan, nan, nan, int(len(rho)))
    mean = float(rho.mean())
    cv = float(rho.std() / mean) if mean > 0 else nan
    p5, p95 = np.percentile(rho, [5, 95])
    spread = float(np.log(p95 / p5)) if p5 > 0 else nan
    both = keep & (d_z > 0)
    pearson = _pearson(np.log(d_z[both]), np.log(d_s[both]))
    return EliteGeometry(mean, cv, spread, pearson, int(len(rho)))


METRICS = {"rho_mean": "elite_rho_mean", "rho_cv": "elite_rho_cv", "log_spread": "elite_log_spread",
           "pearson_log": "elite_pearson_log"}


def elite_geometry_result(elite_latents: np.ndarray, elite_task_states: np.ndarray, sigma: np.ndarray,
                          pairs_array: np.ndarray) -> StageResult:
    """StageResult 'elite_geometry' over pairs: latents (P, E, D), real final task states (P, E, Dt)."""
    per_pair = [elite_geometry(z, s, sigma) for z, s in zip(elite_latents, elite_task_states)]
    out = StageResult("elite_geometry")
    add_pairs(out, pairs_array)
    out.add_array("distances", ("pair",), np.asarray([g.distances for g in per_pair]))
    for field, metric in METRICS.items():
        values = np.asarray([getattr(g, field) for g in per_pair], dtype=np.float64)
        out.add_array(field, ("pair",), values)
        ok = np.isfinite(values)
        out.add_metric(metric, float(values[ok].mean()) if ok.any() else float("nan"), int(ok.sum()), PerUnit(field))
        out.attrs[f"{field}_std"] = float(values[ok].std(ddof=1)) if ok.sum() > 1 else float("nan")
    out.attrs["sigma"] = np.asarray(sigma, dtype=np.float64).tolist()
    return out
